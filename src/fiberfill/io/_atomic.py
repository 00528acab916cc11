"""The output plan: check every output before the work, write them all, or none.

A front-end (the CLI, a batch job, the studio) calls :func:`plan_outputs` before the
long work, so a bad output name costs nothing, and writes inside :func:`writing`, so that
every file (side files included, such as Mitsuba's ``NAME_curves.txt``) goes to a
temporary file first and all are renamed only when all were written. A failure or an
interrupt leaves every existing file as it was and no temporary file behind.

Examples
--------
>>> plan = plan_outputs(["out.npz", "out.xml"], inputs=["bunny.obj"])  # doctest: +SKIP
>>> with writing(plan) as group:                                       # doctest: +SKIP
...     for out in plan.outputs:
...         io.write(aggregate, out)
>>> group.targets  # every file written, side files included           # doctest: +SKIP
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from .._util import FiberfillError, WriteGroup, check_writable_target, write_group

__all__ = ["OutputPlan", "plan_outputs", "side_files", "writing", "Terminated", "sigterm_raises"]


def side_files(path: str | os.PathLike) -> list[Path]:
    """The files a format writes beside ``path`` in its plain form.

    A Mitsuba scene ``NAME.xml`` writes ``NAME_curves.txt`` (and, with several colours or
    a ghost, ``NAME_curves_K.txt`` and ``NAME_ghost.ply``; those are checked as they are
    written); a voxel image ``NAME.npy`` or ``NAME.tif`` writes ``NAME.json``. Every other
    format writes one file. The names come from the format's record (``io.RECORDS``).
    """
    from . import side_file_names

    return side_file_names(path)


@dataclass(frozen=True)
class OutputPlan:
    """Checked outputs and the inputs they must not replace.

    Attributes
    ----------
    outputs : tuple of Path
        The aggregate outputs, in the order given.
    images : tuple of Path
        Previews and plots written beside them.
    inputs : tuple of Path
        Files read by the run; no output (or side file) may be one of them.
    """

    outputs: tuple[Path, ...]
    images: tuple[Path, ...] = ()
    inputs: tuple[Path, ...] = ()


def _name_max(folder: Path) -> int:
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def _check_target(path: Path, inputs: list[tuple[Path, Path, tuple | None]]) -> None:
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise FiberfillError(f"output folder {str(path.parent)!r} does not exist; create it first")
    limit = _name_max(folder)
    if len(os.fsencode(path.name)) > limit:
        raise FiberfillError(
            f"output name {path.name[:40]!r}... is {len(os.fsencode(path.name))} bytes; "
            f"this folder allows at most {limit}"
        )
    check_writable_target(path)
    resolved = path.resolve()
    try:
        st = os.stat(path)
        inode = (st.st_dev, st.st_ino)
    except OSError:
        inode = None
    for given, res, ino in inputs:
        if resolved == res or (inode is not None and inode == ino):
            raise FiberfillError(
                f"output {str(path)!r} is the input {str(given)!r}; name a different output file"
            )


def plan_outputs(outputs, *, images=(), inputs=()) -> OutputPlan:
    """Check outputs before any work: suffix, folder, name length, what is there now.

    Refused, each with one message: an unknown suffix, a missing folder, a name longer
    than the folder allows, a folder or non-regular file (device, pipe) at the path, an
    output or side file that is one of ``inputs`` (by resolved path or inode), and a
    file named twice.

    Parameters
    ----------
    outputs : iterable of path-like
        Aggregate outputs; the suffix picks the format (``io.WRITERS``).
    images : iterable of path-like
        Image outputs (.png/.jpg).
    inputs : iterable of path-like
        Files the run reads; their side files (``NAME.json`` beside a ``NAME.npy``) count
        as inputs too. Names that are not files (``builtin:blob``) are ignored.
    """
    from . import WRITERS

    outputs = tuple(Path(o) for o in outputs)
    images = tuple(Path(i) for i in images if i is not None)
    known = []
    for given in inputs:
        if given is None:
            continue
        # An input's own side files (a density volume's NAME.json of bounds) are read too.
        for p in [Path(given), *side_files(given)]:
            with contextlib.suppress(OSError):
                st = os.stat(p)
                known.append((p, p.resolve(), (st.st_dev, st.st_ino)))
    seen: dict[Path, Path] = {}
    for out in outputs + images:
        suffix = out.suffix.lower()
        # Images: the renderer checks its own suffixes (render.preview.check_image_path).
        if out not in images and suffix not in WRITERS:
            raise FiberfillError(
                f"output {str(out)!r} has suffix {suffix or '(none)'!r}; "
                f"known formats: {', '.join(sorted(WRITERS))}"
            )
        for target in [out, *side_files(out)]:
            _check_target(target, known)
            key = target.resolve()
            if key in seen:
                raise FiberfillError(
                    f"output {str(target)!r} is also written as {str(seen[key])!r}; "
                    "name each file once"
                )
            seen[key] = target
    return OutputPlan(outputs, images, tuple(p for p, _, _ in known))


@contextlib.contextmanager
def writing(plan: OutputPlan) -> Iterator[WriteGroup]:
    """Write the plan's files in the block, all or none (see ``_util.write_group``).

    Yields the group; after the block ``group.targets`` lists every file written, side
    files included.
    """
    with write_group(protect=plan.inputs) as group:
        yield group


class Terminated(BaseException):
    """SIGTERM, raised as an exception so that every temporary file is cleaned up."""


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """Turn SIGTERM into :class:`Terminated` and SIGINT into ``KeyboardInterrupt`` in the
    block (main thread only), so that every temporary file is cleaned up.

    Python runs the handler between bytecodes: a signal that arrives while a compiled
    kernel runs is raised when the kernel returns."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def deliver(signum, frame):
        raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()

    signals = (signal.SIGTERM, signal.SIGINT)
    previous = {sig: signal.signal(sig, deliver) for sig in signals}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
