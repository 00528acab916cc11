"""One studio page's websocket (``Page``): fills for its settings, the newest change
superseding a running one; the fibers go first in one binary message, the measures after.

A fill message is ``{"type": "fill", "id", "settings"}`` and two optional flags:
``"depth": false`` leaves the depth out of the fibers' message (the page colours by kind;
it follows in a depth message), and ``"ack": true`` promises a ``{"type": "drawn", "id"}``
once the fibers are on screen: the depth and the measures wait for it (at most
``DRAWN_WAIT_SECONDS``), so that their work never shares the two cores with the page's
draw. Without the flags the depth comes with the fibers and the measures right after.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time

from starlette.websockets import WebSocket, WebSocketDisconnect

from .. import stop_when
from .._util import FiberfillError, json_safe
from . import _library as lib

log = logging.getLogger(__name__)


#: How long a fill's depth and measures wait for its page's ``drawn`` (a hidden page's
#: frames do not come).
DRAWN_WAIT_SECONDS = 2.0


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
        self.shown = None  # the id of the newest fill the page said it drew
        self.news = asyncio.Event()  # set by each fill or drawn message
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
            if not isinstance(msg, dict):
                continue
            if msg.get("type") == "fill":
                msg["received"] = time.perf_counter()
                self.latest = msg.get("id")
                self.pending = msg
                self.wake.set()
                self.news.set()
            elif msg.get("type") == "drawn":
                self.shown = msg.get("id")
                self.news.set()

    def job(self, fill_id, msg, req, progress):
        """The fill and its geometry message, in the fill worker (None when superseded):
        ``(aggregate, grid, measure, message, times)``, ``times`` the seconds from the
        page's message to this job, of the fill and of the message.

        A newer change stops it within a kernel too: the kernels call ``progress.check``
        between their chunks of work (``fiberfill.stop_when``)."""
        t_job = time.perf_counter()
        with stop_when(progress.check):
            agg, shape, grid, measure = self.studio.aggregate(req, progress)
        if self.latest != fill_id:
            return None
        t_filled = time.perf_counter()
        data = self.studio.geometry(fill_id, req, agg, shape, grid,
                                    depth=msg.get("depth") is not False)  # fmt: skip
        times = {"queued": t_job - msg["received"], "fill": t_filled - t_job,
                 "message": time.perf_counter() - t_filled}  # fmt: skip
        return agg, grid, measure, data, times

    async def _drawn(self, fill_id) -> None:
        """Until the page says it drew fill ``fill_id``, or asks for a newer fill."""
        while self.shown != fill_id and self.latest == fill_id:
            self.news.clear()
            await self.news.wait()

    async def after_frame(self, fill_id, msg, agg, grid, measure, times) -> None:
        """The depth (when the fibers' message left it out) and the measures, in their own
        worker, once the page has drawn the fibers; a newer fill drops them. The measures'
        message has the server's part in ms too (``server``: ``times`` and ``sent``, from
        the page's message until the fibers' message was handed to the socket)."""
        if msg.get("ack") is True:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._drawn(fill_id), DRAWN_WAIT_SECONDS)
        else:
            await asyncio.sleep(0)
        run = lambda f, *a: self.loop.run_in_executor(self.studio.measurer, f, *a)  # noqa: E731
        if self.latest == fill_id and msg.get("depth") is False:
            data = await run(self.studio.depth, fill_id, agg, grid)
            if self.latest == fill_id:
                await self.ws.send_bytes(data)
        if self.latest != fill_id:
            return
        measures = await run(measure)
        if self.latest == fill_id:
            server = {k: round(1000 * v, 2) for k, v in times.items()}
            await self.ws.send_json({"type": "measures", "id": fill_id, "server": server,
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
        # The fibers first, in one binary message; the depth and the measures follow.
        done = await self.loop.run_in_executor(self.studio.fills, self.job, fill_id, msg, req,
                                               self.progress_of(fill_id))  # fmt: skip
        if done is None or self.latest != fill_id:
            return  # superseded while it ran: never shown late
        agg, grid, measure, data, times = done
        await self.ws.send_bytes(data)
        times["sent"] = time.perf_counter() - msg["received"]
        self.measuring = asyncio.ensure_future(
            self.after_frame(fill_id, msg, agg, grid, measure, times)
        )
