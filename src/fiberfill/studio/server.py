"""The studio's server: a Starlette app over the library, one fill worker, a guard in front.

Safety (docs/studio.md): every HTTP request and websocket must carry the studio's own Host
(and Origin, when a browser sends one), else 403; uploads over ``LIMITS["upload_bytes"]``
get 413; counts, resolutions and image sizes beyond ``LIMITS`` are refused with a one-line
message; the only files touched are in a private temporary folder the server names.
"""

from __future__ import annotations

import collections
import hashlib
import json
import logging
import shutil
import tempfile
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from starlette.applications import Starlette
from starlette.responses import Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket

from .._util import FiberfillError
from ..viewer import STATIC as VIEWER_STATIC
from ..viewer.wire import depth_message, geometry_message, ghost_message
from . import _library as lib
from .http import STATIC, HttpRoutes
from .page import Page

log = logging.getLogger(__name__)


class Guard:
    """ASGI middleware: 403 for a Host or Origin that is not the studio's own.

    A page on another site cannot read the studio's answers (same-origin policy) but it can
    send requests and open websockets, and a DNS-rebinding name can pose as the studio's
    origin; checking both headers against the address the studio listens on stops both.
    """

    def __init__(self, app, hosts):
        self.app = app
        self.hosts = hosts  # a callable returning the allowed "host:port" names

    def _allowed(self, scope) -> bool:
        headers = dict(scope.get("headers") or [])
        host = headers.get(b"host", b"").decode("latin-1").lower()
        allowed = self.hosts()
        if host not in allowed:
            return False
        origin = headers.get(b"origin")
        if origin is None:  # not a browser, or a same-origin GET: the Host check suffices
            return True
        return origin.decode("latin-1").lower() in {f"http://{h}" for h in allowed}

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket") or self._allowed(scope):
            return await self.app(scope, receive, send)
        log.warning("refused a %s request with a foreign Host or Origin", scope["type"])
        if scope["type"] == "websocket":
            await receive()  # websocket.connect; closing before accepting answers 403
            await send({"type": "websocket.close", "code": 1008})
            return
        body = b"forbidden: this studio answers only pages it served itself\n"
        await send({"type": "http.response.start", "status": 403,
                    "headers": [(b"content-type", b"text/plain"),
                                (b"content-length", str(len(body)).encode())]})  # fmt: skip
        await send({"type": "http.response.body", "body": body})


class _LRU(collections.OrderedDict):
    def __init__(self, size):
        super().__init__()
        self.size = size

    def get(self, key, make=None):
        if key in self:
            self.move_to_end(key)
            return self[key]
        if make is None:
            return None
        value = make()
        self[key] = value
        while len(self) > self.size:
            self.popitem(last=False)
        return value


class Studio(HttpRoutes):
    """State of one studio: the start shape, uploads, grid cache and the fill worker.

    Parameters
    ----------
    shape : str
        What ``fill`` takes as SHAPE (a mesh path or ``builtin:NAME``), given on the
        command line by the person who started the studio.
    hosts : set of str, optional
        Allowed ``host:port`` names; ``set_address`` fills them once the port is known.
    """

    def __init__(self, shape: str = "builtin:blob", hosts=None):
        self.start_shape = shape
        self.hosts = set(hosts or ())
        self.folder = Path(tempfile.mkdtemp(prefix="fiberfill-studio-"))  # mode 0700
        self.uploads: _LRU = _LRU(8)  # token -> (path, name)
        self.shapes: _LRU = _LRU(4)
        self.grids: _LRU = _LRU(4)
        self.frame_waits: _LRU = _LRU(lib.LIMITS["clients"])  # ?wait=frame: token -> Event
        self.results: _LRU = _LRU(4)  # settings key -> (aggregate, shape, grid, measure)
        self.lock = threading.Lock()  # one fill at a time: each uses every core
        self.fills = ThreadPoolExecutor(1, thread_name_prefix="studio-fill")
        self.renders = ThreadPoolExecutor(1, thread_name_prefix="studio-render")
        # The measures read the shape's exact distance (numpy, igl), beside the
        # fills, so that a page's next fill never waits for the last one's measures.
        self.measurer = ThreadPoolExecutor(1, thread_name_prefix="studio-measure")
        self.rendering = False
        self.clients = 0
        self.http_jobs = 0
        self.app = self._make_app()

    def set_address(self, host: str, port: int) -> None:
        self.hosts = {f"{h}:{port}" for h in {host, "127.0.0.1", "localhost"}}

    def close(self) -> None:
        self.fills.shutdown(wait=False, cancel_futures=True)
        self.renders.shutdown(wait=False, cancel_futures=True)
        self.measurer.shutdown(wait=False, cancel_futures=True)
        for cache in (self.results, self.grids, self.shapes, self.uploads):
            cache.clear()  # the meshes (and their libigl trees) go now, not at teardown
        shutil.rmtree(self.folder, ignore_errors=True)

    # ---- settings -> aggregate -------------------------------------------------------

    def _shape_spec(self, key: str) -> tuple[str, str]:
        """(spec for shape_from_spec, spec shown on the command line) of a page's shape key."""
        from ..shapes import BUILTINS

        if key in ("", "start", None):
            return self.start_shape, self.start_shape
        if key.startswith("builtin:") and key.split(":", 1)[1] in BUILTINS:
            return key, key
        if key.startswith("upload:"):
            found = self.uploads.get(key.split(":", 1)[1])
            if found is None:
                raise FiberfillError(f"uploaded mesh {key!r} is gone; upload it again")
            path, name = found
            return str(path), name
        raise FiberfillError(
            f"shape {key!r} is neither a built-in shape (builtin:NAME) nor an uploaded mesh"
        )

    def request(self, settings: dict) -> dict:
        """Check a page's settings; returns what a fill and the command line need."""
        if not isinstance(settings, dict):
            raise FiberfillError("settings must be an object {shape, args, mixture}")
        spec, shown = self._shape_spec(settings.get("shape"))
        argv = lib.settings_argv(settings.get("args") or {})
        args = lib.parse_settings(argv, spec)
        mixture = settings.get("mixture")
        text = None if mixture in (None, "") else lib.mixture_toml(mixture)
        if text is not None and args.recipe:
            raise FiberfillError("give a shipped --recipe or a mixture from the editor, not both")
        kinds = lib.recipe_kinds(args, text)
        kwargs = lib.fill_inputs(args, kinds)
        if kwargs["rng"] is None:
            raise FiberfillError("--seed is empty; the studio needs a seed to repeat a fill")
        recipe_file = None
        if text is not None:
            digest = hashlib.sha256(text.encode()).hexdigest()[:8]
            recipe_file = f"studio-mixture-{digest}.toml"
        key = json.dumps([spec, argv, text])
        return {
            "spec": spec,
            "args": args,
            "argv": argv,
            "kwargs": kwargs,
            "recipe_text": text,
            "recipe_file": recipe_file,
            "key": key,
            "command": lib.command_line(shown, argv, recipe_file),
        }

    def _shape(self, spec, scale_to):
        from ..shapes import shape_from_spec

        return self.shapes.get((spec, scale_to), lambda: shape_from_spec(spec, scale_to=scale_to))

    def _grid(self, shape, spec, kwargs, progress):
        """The grid ``fill`` would build for these settings (``pipeline.shape_grid``, the
        fill's own, padded for the longest fiber), built once per studio."""
        from ..pipeline import shape_grid

        kinds = lib.fill_kinds(kwargs)
        longest = max(k.length.max for k in kinds)  # only the cache key: shape_grid pads
        bounds = tuple(np.asarray(shape.bounds, float).ravel().tolist())  # repr: 2 ms a fill
        key = (spec, bounds, kwargs["resolution"], kwargs["sdf_method"], longest)
        return self.grids.get(
            key,
            lambda: shape_grid(
                shape,
                kinds,
                resolution=kwargs["resolution"],
                sdf_method=kwargs["sdf_method"],
                sdf_cache=kwargs["sdf_cache"],
                progress=progress,
            ),  # fmt: skip
        )

    def _check_size(self, req, shape, grid):
        """Refuse a fill fraction or density whose count is beyond the studio's limits."""
        from ..pipeline import fiber_count

        kw = req["kwargs"]
        kinds = lib.fill_kinds(kw)
        count = fiber_count(kw["count"], shape.exact_volume or grid.inside_volume(), kinds,
                            fill_fraction=kw["fill_fraction"], density=kw["density"])  # fmt: skip
        mean_vertices = np.mean([k.n_vertices for k in kinds])
        if count > lib.LIMITS["fibers"] or count * mean_vertices > lib.LIMITS["vertices_total"]:
            raise FiberfillError(
                f"these settings ask for {count} fibers; the studio takes at most "
                f"{lib.LIMITS['fibers']} (and {lib.LIMITS['vertices_total']} vertices)"
            )

    def aggregate(self, req, progress=lambda stage, f: None):
        """Fill for a checked request (cached per settings): (aggregate, shape, grid,
        measure). The fill is ``fill_staged``, the command line's fill with its fit
        measures left for ``measure()`` (in the measure worker, after the fibers are sent):
        exactly the measures ``fiberfill fill`` prints for the same settings."""
        from ..staged import fill_staged

        found = self.results.get(req["key"])
        if found is not None:
            return found
        with self.lock:
            shape = self._shape(req["spec"], req["args"].scale_to)
            grid = self._grid(shape, req["spec"], req["kwargs"], progress)
            self._check_size(req, shape, grid)
            agg, measure = fill_staged(shape, **req["kwargs"], grid=grid, progress=progress)
        return self.results.get(req["key"], lambda: (agg, shape, grid, measure))

    # ---- wire format -----------------------------------------------------------------

    def geometry(self, fill_id, req, agg, shape, grid, *, depth=True) -> bytes:
        """The viewer's geometry message (``wire.geometry_message``), its points quantised
        to 16 bits (for display only: exports and renders read the aggregate); with the
        depth on the grid, or without it (``depth()`` makes its own message)."""
        return geometry_message(agg, grid.sample(agg.points) if depth else None, shape.bounds,
                                quantised=True, id=fill_id, command=req["command"],
                                recipe_file=req["recipe_file"],
                                timings={k: agg.measures.get(k)
                                         for k in ("t1", "t2", "I", "fill_seconds")})  # fmt: skip

    def depth(self, fill_id, agg, grid) -> bytes:
        """The depth message of a fill whose geometry went without it (``wire``)."""
        return depth_message(grid.sample(agg.points), id=fill_id)

    def ghost(self, key: str, scale_to: str = "") -> bytes:
        """The shape as triangles: ``[nv u32][nf u32] vertices f32 (V,3) faces u32 (F,3)``."""
        spec, _ = self._shape_spec(key)
        size = None
        if scale_to:
            size = lib.parse_settings(["--scale-to", scale_to], spec).scale_to
        return self._ghost(spec, size)

    def _ghost(self, spec, scale_to):
        return ghost_message(self._shape(spec, scale_to))

    # ---- the app ---------------------------------------------------------------------

    def _make_app(self) -> Guard:
        routes = [
            Route("/", self.page),
            Route("/favicon.ico", lambda request: Response(status_code=204)),
            Route("/api/schema", self.api_schema),
            Route("/api/ghost", self.api_ghost),
            Route("/api/command", self.api_command, methods=["POST"]),
            Route("/api/export", self.api_export, methods=["POST"]),
            Route("/api/recipe", self.api_recipe, methods=["POST"]),
            Route("/api/recipe-table", self.api_recipe_table, methods=["POST"]),
            Route("/api/upload", self.api_upload, methods=["POST"]),
            Route("/api/render", self.api_render, methods=["POST"]),
            Route("/api/frame-wait", self.api_frame_wait),
            Route("/api/frame-drawn", self.api_frame_drawn, methods=["POST"]),
            WebSocketRoute("/ws", self.ws_fill),
            Mount("/static", StaticFiles(directory=STATIC), name="static"),
            # viewer.js and three.js, shared with the notebook widget (fiberfill.viewer)
            Mount("/viewer", StaticFiles(directory=VIEWER_STATIC), name="viewer"),
        ]
        return Guard(Starlette(routes=routes), lambda: self.hosts)

    async def ws_fill(self, ws: WebSocket):
        """Fills for one page: the newest change supersedes a running one (``page.Page``)."""
        await Page(self, ws).run()
