"""A fill in a worker thread, with its progress and a cancel flag (no Blender needed).

The modal operator starts one, reads ``stage`` and ``fraction`` on each timer tick and
calls ``cancel()`` on Esc; the fill stops at its next progress report, or inside a kernel
between its chunks of work (``fiberfill.stop_when``).
"""

from __future__ import annotations

import threading

import fiberfill as ff

__all__ = ["FillJob"]


class _Cancelled(Exception):
    pass


class FillJob:
    """``fiberfill.fill(shape, **kwargs)`` in a daemon thread.

    Attributes
    ----------
    stage, fraction : str, float
        The last progress report (``"grid"``, ``"fit"`` or ``"contact"``; 0 to 1).
    result : Aggregate or None
        Set when the fill finished.
    error : BaseException or None
        Set when it failed (not when it was cancelled).
    cancelled : bool
        True when ``cancel()`` stopped it before the end.
    """

    def __init__(self, shape, kwargs: dict):
        self.shape, self.kwargs = shape, dict(kwargs)
        self.stage, self.fraction = "starting", 0.0
        self.result = self.error = None
        self.cancelled = False
        self._cancel = threading.Event()
        self._thread = threading.Thread(target=self._work, name="fiberfill", daemon=True)

    def _check(self):
        if self._cancel.is_set():
            raise _Cancelled

    def _progress(self, stage, fraction):
        self.stage, self.fraction = stage, float(fraction)
        self._check()

    def _work(self):
        try:
            with ff.stop_when(self._check):
                self.result = ff.fill(self.shape, progress=self._progress, **self.kwargs)
        except _Cancelled:
            self.cancelled = True
        except BaseException as exc:  # reported on Blender's thread by the operator
            self.error = exc

    def start(self) -> FillJob:
        self._thread.start()
        return self

    def cancel(self) -> None:
        """Ask the fill to stop (within a kernel's chunk of work); ``join()`` waits for it."""
        self._cancel.set()

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    @property
    def running(self) -> bool:
        return self._thread.is_alive()
