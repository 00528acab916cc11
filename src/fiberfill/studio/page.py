"""One studio page's websocket (``Page``): fills for its settings, the newest change
superseding a running one; the fibers go first in one binary message, the measures after.
"""

from __future__ import annotations

import asyncio
import logging
import time

from starlette.websockets import WebSocket, WebSocketDisconnect

from .. import stop_when
from .._util import FiberfillError, json_safe
from . import _library as lib

log = logging.getLogger(__name__)


class _Superseded(Exception):
    """A newer change arrived while this fill ran; its result is never shown."""


class Page:
    """The fills of one page: ``run`` serves its websocket until it closes."""

    def __init__(self, studio, ws: WebSocket):
        self.studio, self.ws = studio, ws
        self.latest = None  # the id of the newest fill asked for
        self.pending = None  # its message, until the worker takes it
        self.wake = asyncio.Event()
        self.measuring = None  # the task measuring the last fill shown
        self.loop = None

    async def run(self) -> None:
        studio, ws = self.studio, self.ws
        if studio.clients >= lib.LIMITS["clients"]:
            await ws.accept()
            await ws.send_json({"type": "error", "id": None, "message":
                                f"fiberfill: error: {studio.clients} studio pages are open; "
                                f"the studio serves at most {lib.LIMITS['clients']}"})  # fmt: skip
            await ws.close()
            return
        studio.clients += 1
        await ws.accept()
        self.loop = asyncio.get_running_loop()
        tasks = [asyncio.ensure_future(self.receive()), asyncio.ensure_future(self.work())]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_EXCEPTION)
            for t in done:
                exc = t.exception()
                if exc is not None and not isinstance(exc, WebSocketDisconnect | RuntimeError):
                    log.exception("studio websocket ended", exc_info=exc)
        finally:
            self.latest = object()  # cancels a running fill at its next progress call
            for t in [*tasks, self.measuring]:
                if t is not None:
                    t.cancel()
            studio.clients -= 1
            try:
                await ws.close()
            except (WebSocketDisconnect, RuntimeError):
                pass  # the browser had gone, or the socket was closed already
            except Exception:  # anything else is a bug somewhere; the socket is done with
                log.warning("closing the studio websocket failed", exc_info=True)

    async def receive(self) -> None:
        """Take the page's messages: a fill message becomes the newest asked for."""
        while True:
            try:
                msg = lib.load_json(await self.ws.receive_text())
            except KeyError:  # a binary message
                msg = "fiberfill: error: message is not JSON"
                await self.ws.send_json({"type": "error", "id": None, "message": msg})
                continue
            except FiberfillError as exc:  # too large, too deep, not JSON
                msg = f"fiberfill: error: {exc}"
                await self.ws.send_json({"type": "error", "id": None, "message": msg})
                continue
            if isinstance(msg, dict) and msg.get("type") == "fill":
                self.latest = msg.get("id")
                self.pending = msg
                self.wake.set()

    def job(self, fill_id, req, progress):
        """The fill and its geometry message, in the fill worker (None when superseded).

        A newer change stops it within a kernel too: the kernels call ``progress.check``
        between their chunks of work (``fiberfill.stop_when``)."""
        with stop_when(progress.check):
            agg, shape, grid, measure = self.studio.aggregate(req, progress)
        if self.latest != fill_id:
            return None
        return agg, measure, self.studio.geometry(fill_id, req, agg, shape, grid)

    async def measure(self, fill_id, measure) -> None:
        """Measures after the redraw, in their own worker; a newer fill drops them."""
        await asyncio.sleep(0)
        if self.latest != fill_id:
            return
        measures = await self.loop.run_in_executor(self.studio.measurer, measure)
        if self.latest == fill_id:
            await self.ws.send_json({"type": "measures", "id": fill_id,
                                     "measures": json_safe(measures)})  # fmt: skip

    def progress_of(self, fill_id):
        """The progress callback of fill ``fill_id``: it sends at most every 0.1 s, and
        raises ``_Superseded`` once a newer fill is asked for."""
        # A fill that ends within 0.1 s sends no progress: its fibers come next.
        last = [time.monotonic(), False]
        stage_now = [None]

        def check():
            # A grid is built once and serves the next settings too: let it finish.
            if self.latest != fill_id and stage_now[0] != "grid":
                raise _Superseded

        def progress(stage, fraction):
            stage_now[0] = stage
            check()
            now = time.monotonic()
            if now - last[0] > 0.1 or (fraction >= 1 and last[1]):
                last[0], last[1] = now, True
                asyncio.run_coroutine_threadsafe(
                    self.ws.send_json({"type": "progress", "id": fill_id, "stage": stage,
                                       "fraction": float(fraction)}), self.loop)  # fmt: skip

        progress.check = check
        return progress

    async def work(self) -> None:
        """Fill the newest settings, one fill at a time."""
        while True:
            await self.wake.wait()
            self.wake.clear()
            msg, self.pending = self.pending, None
            if msg is None:
                continue
            fill_id = msg.get("id")
            try:
                await self._fill(fill_id, msg)
            except _Superseded:
                continue
            except FiberfillError as exc:
                await self.ws.send_json({"type": "error", "id": fill_id,
                                         "message": f"fiberfill: error: {exc}"})  # fmt: skip
            except MemoryError:
                await self.ws.send_json({"type": "error", "id": fill_id, "message":
                                         "fiberfill: error: out of memory; ask for fewer "
                                         "fibers"})  # fmt: skip

    async def _fill(self, fill_id, msg) -> None:
        req = self.studio.request(msg.get("settings"))
        # The fibers first, in one binary message; the measures follow.
        done = await self.loop.run_in_executor(self.studio.fills, self.job, fill_id, req,
                                               self.progress_of(fill_id))  # fmt: skip
        if done is None or self.latest != fill_id:
            return  # superseded while it ran: never shown late
        _, measure, data = done
        await self.ws.send_bytes(data)
        self.measuring = asyncio.ensure_future(self.measure(fill_id, measure))
