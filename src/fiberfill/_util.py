"""Small shared helpers: the error type, the rng convention, atomic file writes."""

from __future__ import annotations

import contextlib
import contextvars
import json
import math
import os
import signal
import stat
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np

#: The largest coordinate accepted anywhere (a mesh, saved fibers): beyond it float
#: precision is gone and squared distances approach overflow.
MAX_COORDINATE = 1e12
#: The largest fiber radius (the largest shape fiberfill takes; its square stays finite).
MAX_RADIUS = 1e9


#: Where Linux says how much memory can be allocated (``available_memory``).
MEMINFO = "/proc/meminfo"


def available_memory(meminfo: str | None = None) -> int | None:
    """Bytes the kernel says can be allocated without swapping (``MemAvailable`` of
    ``meminfo``, default ``MEMINFO``: free memory plus the page cache it can drop), else
    the free pages (``SC_AVPHYS_PAGES``), or None where neither is known. Every memory
    guard (a fill, a voxel image, an .npz read) reads this one.

    ``SC_AVPHYS_PAGES`` counts free pages only, which on a machine that has read a few
    files is far less than what can be used: it is the fallback, not the measure.
    """
    try:
        with open(MEMINFO if meminfo is None else meminfo, encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


class FiberfillError(ValueError):
    """Bad input: the message says what came in and what is required.

    The CLI prints the message on one line and exits with code 2.
    """


#: The environment variable by which a person chooses numpy's use of huge pages; when it
#: is set, ``small_pages`` leaves numpy's choice alone.
HUGEPAGE_ENV = "NUMPY_MADVISE_HUGEPAGE"


@contextlib.contextmanager
def small_pages() -> Iterator[None]:
    """Allocate numpy arrays without asking the kernel for transparent huge pages, for the
    duration (then restore numpy's setting).

    numpy marks large arrays for huge pages (``madvise``). Where the kernel then compacts
    memory to find them on first touch (THP ``defrag`` set to ``madvise``, a common
    default), a fill's fresh arrays cost far more to touch than huge pages save: the
    million-fiber command on the project's 2-core machine (load about 3) took 33-35 s with
    them (18-21 s of it in the kernel) and 24-29 s without (9-10 s). ``fill`` runs under
    it. Setting ``NUMPY_MADVISE_HUGEPAGE`` yourself keeps numpy's choice."""
    try:
        from numpy._core.multiarray import _set_madvise_hugepage
    except ImportError:  # another numpy layout: leave it be
        _set_madvise_hugepage = None
    if _set_madvise_hugepage is None or HUGEPAGE_ENV in os.environ:
        yield
        return
    previous = _set_madvise_hugepage(False)
    try:
        yield
    finally:
        _set_madvise_hugepage(previous)


def as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    """Normalise ``rng`` (a Generator, a seed or None) to a Generator, once, at the edge."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, int | np.integer):
        if rng is not None and rng < 0:
            raise FiberfillError(f"seed is {rng}; it must be a whole number >= 0")
        return np.random.default_rng(rng)
    raise FiberfillError(f"rng must be a numpy Generator, an int seed or None, got {rng!r}")


def json_safe(value):
    """``value`` as strict JSON data: numpy arrays and scalars made plain, tuples made
    lists, keys made strings, NaN and infinity made None (every JSON reader loads it).
    The one conversion for every JSON fiberfill writes (.npz params and measures, USD,
    Alembic and glTF metadata; the batch records and the studio's messages should use it).

    Examples
    --------
    >>> json_safe({"n": np.int64(3), "t": float("nan"), "xs": np.arange(2.0)})
    {'n': 3, 't': None, 'xs': [0.0, 1.0]}
    """
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def json_text(value) -> str:
    """Strict JSON text of ``value`` (see ``json_safe``)."""
    return json.dumps(json_safe(value), allow_nan=False)


def check_finite(name: str, a: np.ndarray) -> None:
    """Raise if ``a`` holds NaN or infinity."""
    bad = ~np.isfinite(a)
    if bad.any():
        raise FiberfillError(
            f"{name} has {int(bad.sum())} NaN or infinite values; all values must be finite"
        )


def _umask_from_proc(status: str = "/proc/self/status") -> int | None:
    """The umask as Linux reports it (``Umask:`` of ``/proc/self/status``, Linux 4.7+),
    read without changing it; None where it is not reported."""
    try:
        with open(status, encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return None


def _umask_at_import() -> int:
    """The umask where ``/proc`` does not report it: read by setting it and setting it back,
    once, when fiberfill is imported (before any thread of its own, or of the studio's or
    a batch's, writes a file)."""
    umask = _umask_from_proc()
    if umask is None:
        umask = os.umask(0o022)
        os.umask(umask)
    return umask


_UMASK = _umask_at_import()


def process_umask() -> int:
    """The process's umask, for the mode of the files fiberfill writes: read from
    ``/proc/self/status`` where Linux reports it (so a later ``os.umask`` is followed),
    else the one read at import. Never set here: ``os.umask`` is process-wide, and
    swapping it to read it would race with other threads creating files."""
    umask = _umask_from_proc()
    return _UMASK if umask is None else umask


#: Temporary files are named ``.STEM.tmp-PID-RANDOMSUFFIX``; the tag and the pid let a later
#: run tell a stale one (its writer is gone) from one being written now.
TMP_TAG = ".tmp-"
#: The stem is cut to this many characters in a temporary name, so a long output name
#: (up to the folder's limit, 255 bytes on most) never makes its temporary name too long.
_TMP_STEM = 40

_group: contextvars.ContextVar[WriteGroup | None] = contextvars.ContextVar(
    "fiberfill_write_group", default=None
)


def temp_prefix(path: Path) -> str:
    """The start of a temporary name for ``path`` (see ``TMP_TAG``)."""
    return f".{path.stem[:_TMP_STEM]}{TMP_TAG}{os.getpid()}-"


def temp_owner(name: str) -> int | None:
    """The pid that wrote the temporary file ``name``, or None if ``name`` is not one."""
    if not name.startswith(".") or TMP_TAG not in name:
        return None
    rest = name.rsplit(TMP_TAG, 1)[1]
    pid = rest.split("-", 1)[0]
    return int(pid) if pid.isdigit() else None


def check_writable_target(path: Path) -> None:
    """Refuse a target that a rename would destroy wrongly: a folder or a non-regular file."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise FiberfillError(f"output {str(path)!r} cannot be checked: {exc.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise FiberfillError(f"output {str(path)!r} is a folder; name a file in it")
    if not stat.S_ISREG(st.st_mode):
        raise FiberfillError(
            f"output {str(path)!r} exists and is not a regular file (a device, pipe or "
            "socket); fiberfill replaces only regular files"
        )


def check_regular(path: str | os.PathLike, what: str, limit: int | None = None) -> int:
    """The size of the regular file ``path`` (links followed), else one error: it does not
    exist, is a folder, a device or FIFO (never opened, so nothing blocks), or is over
    ``limit`` bytes."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise FiberfillError(f"{what} {str(path)!r} does not exist") from None
    except OSError as exc:
        raise FiberfillError(f"cannot read {what} {str(path)!r}: {exc.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise FiberfillError(f"{what} {str(path)!r} is a folder; name a file")
    if not stat.S_ISREG(st.st_mode):
        raise FiberfillError(
            f"{what} {str(path)!r} is not a regular file (a device, pipe or socket)"
        )
    if limit is not None and st.st_size > limit:
        raise FiberfillError(f"{what} {str(path)!r} is {st.st_size} bytes; the limit is {limit}")
    return st.st_size


def read_regular(path: str | os.PathLike, what: str, limit: int) -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them, else one error.

    Opened without blocking (a FIFO does not wait for a writer) and checked on the open
    file, so a device (``/dev/zero``), a FIFO, a socket or a folder, a link to one
    included, is refused before anything is read; so is a file over ``limit`` bytes.
    ``what`` names the file in the message ("jobs file").
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise FiberfillError(f"{what} {str(path)!r} does not exist") from None
    except IsADirectoryError:
        raise FiberfillError(f"{what} {str(path)!r} is a folder; name a file") from None
    except OSError as exc:
        raise FiberfillError(f"cannot read {what} {str(path)!r}: {exc.strerror}") from None
    st = os.fstat(fd)
    if stat.S_ISDIR(st.st_mode):
        os.close(fd)
        raise FiberfillError(f"{what} {str(path)!r} is a folder; name a file")
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(st.st_mode):
            raise FiberfillError(
                f"{what} {str(path)!r} is not a regular file (a device, pipe or socket)"
            )
        if st.st_size > limit:
            raise FiberfillError(
                f"{what} {str(path)!r} is {st.st_size} bytes; the limit is {limit}"
            )
        try:
            data = f.read(limit + 1)
        except OSError as exc:
            raise FiberfillError(f"cannot read {what} {str(path)!r}: {exc.strerror}") from None
    if len(data) > limit:  # grew while read
        raise FiberfillError(f"{what} {str(path)!r} is over {limit} bytes")
    return data


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back in the block; they take effect when it ends.

    The handlers are swapped for a recorder rather than masking the signals, because a
    mask covers one thread only and the kernel hands a process signal to any thread
    that leaves it open (the kernels', USD's). Main thread only: elsewhere Python runs no
    signal handlers anyway.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    held = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, lambda signum, frame: caught.append(signum)) for s in held}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        for s in caught[:1]:
            signal.raise_signal(s)


class WriteGroup:
    """Outputs written together: each to a temporary file, all renamed only at the end.

    Made by :func:`write_group`; :func:`atomic_path` joins the active group. ``protect``
    holds files (the inputs) that no output may replace, compared by resolved path and
    by inode, so an alias (``sub/../x.obj``, a hard or symbolic link) is caught too.
    """

    def __init__(self, protect=()):
        self.pending: list[tuple[Path, Path]] = []
        self.committed: list[Path] = []
        self._protect = []
        for p in protect:
            p = Path(p)
            with contextlib.suppress(OSError):
                st = os.stat(p)
                self._protect.append((p, p.resolve(), (st.st_dev, st.st_ino)))

    def check(self, path: Path) -> None:
        """Raise if ``path`` is a protected input or already written in this group."""
        resolved = path.resolve()
        try:
            st = os.stat(path)
            inode = (st.st_dev, st.st_ino)
        except OSError:
            inode = None
        for given, res, ino in self._protect:
            if resolved == res or inode == ino:
                raise FiberfillError(
                    f"output {str(path)!r} is the input {str(given)!r}; "
                    "name a different output file"
                )
        if any(target.resolve() == resolved for _, target in self.pending):
            raise FiberfillError(f"output {str(path)!r} is named twice; name each file once")

    @property
    def targets(self) -> list[Path]:
        """The files this group writes, in the order they were written."""
        return self.committed + [target for _, target in self.pending]

    def commit(self) -> None:
        """Rename every temporary file onto its target, with SIGINT and SIGTERM held back
        so that an interrupt finds all old files or all new ones.

        The hook of :func:`before_commit` runs first: if it raises, nothing is renamed."""
        hook = _before_commit.get()
        if hook is not None and self.pending:
            hook()
        with _signals_held():
            while self.pending:
                tmp, target = self.pending[0]
                os.replace(tmp, target)
                self.committed.append(target)
                self.pending.pop(0)

    def discard(self) -> None:
        for tmp, _ in self.pending:
            with contextlib.suppress(OSError):
                tmp.unlink()
        self.pending = []


#: Called by every write group just before it renames its files (see before_commit).
_before_commit: contextvars.ContextVar = contextvars.ContextVar("before_commit", default=None)


@contextlib.contextmanager
def before_commit(hook) -> Iterator[None]:
    """Run ``hook()`` in the block whenever a write group is about to replace its targets.

    The CLI flushes its report there: a standard output that cannot take it (a full disk,
    ``/dev/full``) then fails the command with every old output kept.
    """
    token = _before_commit.set(hook)
    try:
        yield
    finally:
        _before_commit.reset(token)


@contextlib.contextmanager
def write_group(protect=()) -> Iterator[WriteGroup]:
    """Group the writes in the block: every :func:`atomic_path` in it writes a temporary
    file, and the targets are replaced only when the whole block has succeeded.

    On any exception (a writer's limit, a full disk, Ctrl-C, SIGTERM raised as an
    exception) every temporary file is removed and no target is touched.

    Parameters
    ----------
    protect : iterable of path-like
        Inputs no output may replace (see :class:`WriteGroup`).
    """
    group = WriteGroup(protect)
    token = _group.set(group)
    try:
        yield group
        _group.reset(token)
        token = None
        group.commit()
    finally:
        if token is not None:
            _group.reset(token)
        group.discard()


@contextlib.contextmanager
def outside_write_group() -> Iterator[None]:
    """Write scratch files in the block at once, outside any :func:`write_group`."""
    token = _group.set(None)
    try:
        yield
    finally:
        _group.reset(token)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, alone: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only on success.

    A failed write (an exception, a full disk) leaves no file at ``path`` and removes the
    temporary one, so a reader never sees a half-written file. Inside :func:`write_group`
    the rename waits for the end of the group (``alone=True`` opts out: the grid cache).
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise FiberfillError(f"output folder {str(folder)!r} does not exist; create it first")
    check_writable_target(path)
    group = None if alone else _group.get()
    if group is not None:
        group.check(path)
    # Keep the suffix: some writers (USD, trimesh) choose the format from it. Signals are
    # held while the file is made and named, so an interrupt (delivered when they are let
    # through) always finds ``tmp`` set and the handlers below remove the file.
    tmp = None
    try:
        with _signals_held():
            fd, name = tempfile.mkstemp(prefix=temp_prefix(path), suffix=path.suffix, dir=folder)
            os.close(fd)
            tmp = Path(name)
        yield tmp
        # mkstemp makes the file private (0600); give it the mode a plain open() would.
        os.chmod(tmp, 0o666 & ~process_umask())
        if group is None:
            os.replace(tmp, path)
        else:
            group.pending.append((tmp, path))
    except OSError as exc:
        _remove(tmp)
        if isinstance(exc, FileNotFoundError | IsADirectoryError | PermissionError) and (
            exc.filename not in (None, str(tmp))
        ):
            raise  # about another file; the caller's message names it
        raise FiberfillError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
    except BaseException:
        _remove(tmp)
        raise


def _remove(tmp: Path | None) -> None:
    if tmp is not None:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
