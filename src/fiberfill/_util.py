"""Small shared helpers: the error type, the rng convention, atomic file writes."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np


class FiberfillError(ValueError):
    """Bad input: the message says what came in and what is required.

    The CLI prints the message on one line and exits with code 2.
    """


def as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    """Normalise ``rng`` (a Generator, a seed or None) to a Generator, once, at the edge."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, int | np.integer):
        return np.random.default_rng(rng)
    raise FiberfillError(f"rng must be a numpy Generator, an int seed or None, got {rng!r}")


def check_finite(name: str, a: np.ndarray) -> None:
    """Raise if ``a`` holds NaN or infinity."""
    bad = ~np.isfinite(a)
    if bad.any():
        raise FiberfillError(
            f"{name} has {int(bad.sum())} NaN or infinite values; all values must be finite"
        )


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only on success.

    A failed write (an exception, a full disk) leaves no file at ``path`` and removes the
    temporary one, so a reader never sees a half-written file.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise FiberfillError(f"output folder {str(folder)!r} does not exist; create it first")
    # Keep the suffix: some writers (USD, trimesh) choose the format from it.
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.tmp-", suffix=path.suffix, dir=folder)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        # mkstemp makes the file private (0600); give it the mode a plain open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
