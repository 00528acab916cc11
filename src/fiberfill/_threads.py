"""How many threads the compiled kernels use.

Three settings, the first that is set wins: ``using_threads(n)`` for the calling thread
(``fill(..., threads=n)``), ``set_threads(n)`` for the process (the CLI's ``--threads``), and
the ``FIBERFILL_THREADS`` environment variable; else every core this process may run on.
The kernels split independent items between threads, so the result is the same on any
count; only the time changes.
"""

from __future__ import annotations

import functools
import math
import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager

#: The environment variable that sets the kernels' threads.
THREADS_ENV = "FIBERFILL_THREADS"
#: The most threads a kernel starts (each call starts its own: a count beyond any machine's
#: cores only costs memory and start-up).
MAX_THREADS = 256

_local = threading.local()
_process: int | None = None


@functools.cache
def available_cores() -> int:
    """The cores this process may run on (its affinity mask, where the system has one),
    read once: ``threads()`` runs before every kernel call."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


os.register_at_fork(after_in_child=available_cores.cache_clear)  # a child may be pinned anew


def env_problem() -> str | None:
    """``FIBERFILL_THREADS`` checked: the problem in one line, or None where it is unset or
    a whole number >= 1. A bad value is removed from the environment (and ignored)."""
    text = os.environ.get(THREADS_ENV)
    if text is None or (text.strip().isdigit() and 1 <= int(text) <= MAX_THREADS):
        return None
    del os.environ[THREADS_ENV]
    return (
        f"{THREADS_ENV} is {text!r}; it must be a whole number from 1 to {MAX_THREADS}, or "
        "unset (use --threads N to limit the threads)"
    )


def check_threads(n: object, what: str = "threads") -> int:
    """``n`` as a thread count, or FiberfillError saying what is required."""
    ok = isinstance(n, int | float) and not isinstance(n, bool) and math.isfinite(n)
    if not ok or n != int(n) or not 1 <= int(n) <= MAX_THREADS:
        from ._util import FiberfillError

        raise FiberfillError(f"{what} is {n!r}; it must be a whole number from 1 to {MAX_THREADS}")
    return int(n)


def threads() -> int:
    """The worker threads a kernel called from this thread uses."""
    n = getattr(_local, "n", None)
    if n is not None:
        return n
    if _process is not None:
        return _process
    text = os.environ.get(THREADS_ENV, "").strip()
    if text.isdigit() and 1 <= int(text) <= MAX_THREADS:
        return int(text)
    return min(available_cores(), MAX_THREADS)


def set_threads(n: int | None) -> None:
    """The kernels' threads for the whole process (None: back to the environment or every
    core)."""
    global _process
    _process = None if n is None else check_threads(n)


@contextmanager
def _local_setting(name: str, value) -> Iterator[None]:
    """This thread's setting ``name`` is ``value`` in the block, then what it was."""
    previous = getattr(_local, name, None)
    setattr(_local, name, value)
    try:
        yield
    finally:
        setattr(_local, name, previous)


@contextmanager
def using_threads(n: int | None) -> Iterator[None]:
    """Within the block, kernels called from this thread use ``n`` threads (None: no
    change)."""
    if n is None:
        yield
        return
    with _local_setting("n", check_threads(n)):
        yield


def with_threads(func):
    """Decorate a library function whose ``threads=`` keyword sets the kernels' threads for
    the call (``using_threads``)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with using_threads(kwargs.get("threads")):
            return func(*args, **kwargs)

    return wrapper


@contextmanager
def stop_when(check) -> Iterator[None]:
    """Within the block, a kernel called from this thread calls ``check()`` between its
    chunks of work, at most every 50 ms, and stops once it raises: the kernel's call then
    raises that exception (a superseded studio fill, a cancelled Blender fill). Without it a
    kernel can still be stopped by a signal (Ctrl-C, SIGTERM) in the main thread.

    ``check`` runs with the GIL, in the thread that called the kernel; it must be quick.
    """
    with _local_setting("stop", check):
        yield


def poll() -> None:
    """Called by the compiled kernels (``Interrupt`` in ``native/common.hpp``): this
    thread's ``stop_when`` check, if any."""
    check = getattr(_local, "stop", None)
    if check is not None:
        check()


def interruptible(func, *args, **kwargs):
    """``func(*args, **kwargs)`` on a helper thread while this one waits, looking every
    20 ms for a signal (in the main thread) and at ``stop_when``'s check: for one library
    call of seconds that cannot look itself (scipy's distance transform in a fine grid).

    A stop raises here at once; the helper runs on to its end in the background and its
    result is dropped."""
    box = {}

    def run():
        try:
            box["value"] = func(*args, **kwargs)
        except BaseException as exc:  # raised again in the waiting thread
            box["error"] = exc

    helper = threading.Thread(target=run, name="fiberfill-helper", daemon=True)
    helper.start()
    while helper.is_alive():
        helper.join(0.02)  # a signal's handler runs here, in the main thread
        poll()
    if "error" in box:
        raise box["error"]
    return box["value"]


class Beside:
    """``func(*args)`` started on a thread of its own, beside what this thread does next
    (the kernels, numpy's random draws and file writes release the GIL), with this
    thread's kernel threads and ``stop_when`` check. ``wait()`` joins it and returns its
    value or raises what it raised; ``cancel()`` stops it between two chunks of a kernel's
    work (its caller failed or was interrupted: a signal reaches only the main thread) and
    joins it.

    With one kernel thread (``--threads 1``: a fill on one core) it runs at once, in this
    thread, and ``wait()`` gives what it gave. ``alone()`` says which it will be."""

    def __init__(self, func, *args):
        self._box: dict = {}
        self._cancelled = threading.Event()
        self._caller_check = getattr(_local, "stop", None)
        n = threads()
        if n < 2:
            try:
                self._box["value"] = func(*args)
            except Exception as exc:  # raised by wait(), as from a thread
                self._box["error"] = exc
            self._thread = None
            return

        def run():
            try:
                with using_threads(n), stop_when(self._check):
                    self._box["value"] = func(*args)
            except BaseException as exc:  # raised again in the waiting thread
                self._box["error"] = exc

        self._thread = threading.Thread(target=run, name="fiberfill-beside", daemon=True)
        self._thread.start()

    def _check(self) -> None:
        if self._cancelled.is_set():
            raise _Cancelled
        if self._caller_check is not None:
            self._caller_check()

    @staticmethod
    def alone() -> bool:
        """Whether a ``Beside`` made now runs at once, in this thread."""
        return threads() < 2

    def wait(self):
        if self._thread is not None:
            self._thread.join()
        if "error" in self._box:
            raise self._box.pop("error")
        return self._box.get("value")

    def cancel(self, join: bool = True) -> None:
        """Stop the work (at its kernel's next look) and, with ``join``, wait for its end."""
        self._cancelled.set()
        if join and self._thread is not None:
            self._thread.join()
            self._box.pop("error", None)


class _Cancelled(Exception):
    """``Beside.cancel`` stopped the work."""


# A bad FIBERFILL_THREADS is dropped when the package loads (``fiberfill/__init__`` imports
# this module first) and the CLI reports it as one line.
ENV_PROBLEM = env_problem()
