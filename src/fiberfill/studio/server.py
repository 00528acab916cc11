"""The studio's server: a Starlette app over the library, one fill worker, a guard in front.

Safety (docs/studio.md): every HTTP request and websocket must carry the studio's own Host
(and Origin, when a browser sends one), else 403; uploads over ``LIMITS["upload_bytes"]``
get 413; counts, resolutions and image sizes beyond ``LIMITS`` are refused with a one-line
message; the only files touched are in a private temporary folder the server names.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import hashlib
import io as _bytesio
import json
import logging
import secrets
import shutil
import struct
import tempfile
import threading
import time
import tomllib
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from starlette.applications import Starlette
from starlette.background import BackgroundTask
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from .. import io as ff_io
from .._util import FiberfillError, json_safe
from . import _library as lib

log = logging.getLogger(__name__)

STATIC = Path(__file__).parent / "static"

#: Mesh suffixes an upload may have (what ``shapes.load_mesh`` reads).
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb")


class _Superseded(Exception):
    """A newer change arrived while this fill ran; its result is never shown."""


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


def _error_json(message: str, status: int = 400) -> JSONResponse:
    return JSONResponse({"error": f"fiberfill: error: {message}"}, status_code=status)


class Studio:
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
        self.results: _LRU = _LRU(4)  # settings key -> (aggregate, shape)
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
        """The grid ``fill`` would build for these settings, built once per studio."""
        from ..sdf import sdf_grid

        longest = max(k.length.max for k in _kinds(kwargs))
        bounds = tuple(np.asarray(shape.bounds, float).ravel().tolist())  # repr: 2 ms a fill
        key = (spec, bounds, kwargs["resolution"], kwargs["sdf_method"], longest)
        return self.grids.get(
            key,
            lambda: sdf_grid(
                shape,
                resolution=kwargs["resolution"],
                method=kwargs["sdf_method"],
                cache=kwargs["sdf_cache"],
                max_fiber_length=longest,
                progress=lambda f: progress("grid", f),
            ),
        )

    def _check_size(self, req, shape, grid):
        """Refuse a fill fraction or density whose count is beyond the studio's limits."""
        from ..pipeline import fiber_count

        kw = req["kwargs"]
        kinds = _kinds(kw)
        count = fiber_count(kw["count"], shape.exact_volume or grid.inside_volume(), kinds,
                            fill_fraction=kw["fill_fraction"], density=kw["density"])  # fmt: skip
        mean_vertices = np.mean([k.n_vertices for k in kinds])
        if count > lib.LIMITS["fibers"] or count * mean_vertices > lib.LIMITS["vertices_total"]:
            raise FiberfillError(
                f"these settings ask for {count} fibers; the studio takes at most "
                f"{lib.LIMITS['fibers']} (and {lib.LIMITS['vertices_total']} vertices)"
            )

    def aggregate(self, req, progress=lambda stage, f: None):
        """Fill for a checked request (cached per settings); returns (aggregate, shape, grid)."""
        from ..pipeline import fill

        found = self.results.get(req["key"])
        if found is not None:
            return found
        with self.lock:
            shape = self._shape(req["spec"], req["args"].scale_to)
            grid = self._grid(shape, req["spec"], req["kwargs"], progress)
            self._check_size(req, shape, grid)
            kwargs = req["kwargs"] | {"measures": "none"}  # measured beside, in measures()
            agg = fill(shape, **kwargs, grid=grid, progress=progress)
        return self.results.get(req["key"], lambda: (agg, shape, grid))

    def measures(self, req, agg, shape, grid) -> dict:
        """The measures of SPEC §7 at the command line's default level (``fast``: exact
        where cheap, by the fill's ``grid`` where not), added to the aggregate's own."""
        from ..measure import fit_measures

        if "vertex_containment" not in agg.measures:
            t0 = time.perf_counter()
            rng = np.random.default_rng(agg.params["seed"])
            extra = fit_measures(shape, agg.points, agg.counts, agg.lengths, level="fast",
                                 grid=grid, rng=rng)  # fmt: skip
            extra["measure_seconds"] = time.perf_counter() - t0
            agg.measures.update(extra)
        return agg.measures

    # ---- wire format -----------------------------------------------------------------

    def geometry(self, fill_id, req, agg, shape, grid) -> bytes:
        """One binary message: a JSON header, then float32/int32 arrays, 4-byte aligned.

        Arrays: points (V, 3) f32, counts (F,) i32, kinds (F,) i32, radii (F,) f32,
        depth (V,) f32 (signed distance to the surface on the grid; < 0 inside).
        """
        sd = grid.sample(agg.points)
        kinds_meta = [
            {"name": k["name"], "color": k["color"], "radius": k["radius"]}
            for k in agg.params["kinds"]
        ]
        lo, hi = (np.asarray(b, float).tolist() for b in shape.bounds)
        header = {
            "type": "geometry",
            "id": fill_id,
            "fibers": int(agg.n_fibers),
            "vertices": int(len(agg.points)),
            "kinds": kinds_meta,
            "bounds": [lo, hi],
            "seed": agg.params["seed"],
            "command": req["command"],
            "recipe_file": req["recipe_file"],
            "timings": {k: agg.measures.get(k) for k in ("t1", "t2", "I", "fill_seconds")},
        }
        text = json.dumps(header).encode()
        text += b" " * (-(len(text) + 4) % 4)
        V, F = len(agg.points), agg.n_fibers
        kinds = agg.kinds if agg.kinds is not None else np.zeros(F, np.int32)
        # One buffer, each array converted straight into its place, then one copy into the
        # bytes ASGI asks for (100k fibers are 52 MB).
        out = np.empty(4 + len(text) + 4 * (3 * V + 3 * F + V), np.uint8)
        out[:4] = np.frombuffer(struct.pack("<I", len(text)), np.uint8)
        out[4 : 4 + len(text)] = np.frombuffer(text, np.uint8)
        at = 4 + len(text)
        for arr, dtype in ((agg.points, np.float32), (agg.counts, np.int32), (kinds, np.int32),
                           (agg.radii, np.float32), (sd, np.float32)):  # fmt: skip
            n = np.size(arr)
            out[at : at + 4 * n].view(dtype)[:] = np.ravel(arr)
            at += 4 * n
        return out.tobytes()

    def ghost(self, key: str, scale_to: str = "") -> bytes:
        """The shape as triangles: ``[nv u32][nf u32] vertices f32 (V,3) faces u32 (F,3)``."""
        spec, _ = self._shape_spec(key)
        size = None
        if scale_to:
            size = lib.parse_settings(["--scale-to", scale_to], spec).scale_to
        return self._ghost(spec, size)

    def _ghost(self, spec, scale_to):
        from ..shapes import Mesh

        shape = self._shape(spec, scale_to)
        if isinstance(shape, Mesh):
            v, f = shape.vertices, shape.faces
        elif hasattr(shape, "vertices"):
            return struct.pack("<II", 0, 0)
        else:
            import igl

            lo, hi = (np.asarray(b, float) for b in shape.bounds)
            pad = 0.05 * (hi - lo).max()
            n = 48
            axes = [np.linspace(lo[i] - pad, hi[i] + pad, n) for i in range(3)]
            gz, gy, gx = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
            pts = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
            v, f, _ = igl.marching_cubes(np.asarray(shape.sdf(pts), float), pts, n, n, n, 0.0)
        v = np.ascontiguousarray(v, np.float32)
        f = np.ascontiguousarray(f, np.uint32)
        return struct.pack("<II", len(v), len(f)) + v.tobytes() + f.tobytes()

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
            WebSocketRoute("/ws", self.ws_fill),
            Mount("/static", StaticFiles(directory=STATIC), name="static"),
        ]
        return Guard(Starlette(routes=routes), lambda: self.hosts)

    async def page(self, request: Request):
        return FileResponse(STATIC / "index.html", headers={"cache-control": "no-store"})

    async def api_schema(self, request: Request):
        out = lib.schema()
        out["start_shape"] = self.start_shape
        return JSONResponse(out)

    async def api_ghost(self, request: Request):
        try:
            async with self._http_job():
                data = await self._run(
                    self.fills,
                    self.ghost,
                    request.query_params.get("shape", "start"),
                    request.query_params.get("scale_to", ""),
                )
        except FiberfillError as exc:
            return _error_json(str(exc))
        return Response(data, media_type="application/octet-stream")

    async def _json(self, request: Request, limit=1 << 20) -> dict:
        body = await request.body()
        if len(body) > limit:
            raise FiberfillError(f"request of {len(body)} bytes; the studio takes {limit}")
        try:
            data = json.loads(body or b"{}")
        except (ValueError, UnicodeDecodeError):
            raise FiberfillError("request is not JSON") from None
        if not isinstance(data, dict):
            raise FiberfillError("request must be a JSON object")
        return data

    async def _run(self, pool, fn, *a):
        return await asyncio.get_running_loop().run_in_executor(pool, fn, *a)

    @contextlib.asynccontextmanager
    async def _http_job(self):
        """At most ``LIMITS["http_jobs"]`` exports, uploads and ghosts wait for the worker."""
        if self.http_jobs >= lib.LIMITS["http_jobs"]:
            raise FiberfillError(
                f"{self.http_jobs} exports and uploads are waiting; the studio queues at most "
                f"{lib.LIMITS['http_jobs']}: try again in a moment"
            )
        self.http_jobs += 1
        try:
            yield
        finally:
            self.http_jobs -= 1

    async def api_command(self, request: Request):
        try:
            req = self.request((await self._json(request)).get("settings"))
        except FiberfillError as exc:
            return _error_json(str(exc))
        return JSONResponse({"command": req["command"], "recipe_file": req["recipe_file"]})

    async def api_recipe(self, request: Request):
        """The current fiber kinds as a recipe TOML file (a download)."""
        try:
            req = self.request((await self._json(request)).get("settings"))
            text = req["recipe_text"] or _kinds_toml(req)
        except FiberfillError as exc:
            return _error_json(str(exc))
        name = req["recipe_file"] or "studio-recipe.toml"
        return Response(text, media_type="application/toml", headers=_attachment(name))

    async def api_recipe_table(self, request: Request):
        """A recipe file's text, checked by the library, as the table the editor shows."""
        from ..beyond.mixture import parse_recipe

        try:
            text = (await self._json(request)).get("text")
            if not isinstance(text, str):
                raise FiberfillError("give the recipe's TOML text")
            parse_recipe(text, source="uploaded recipe")
            table = tomllib.loads(text)
        except FiberfillError as exc:
            return _error_json(str(exc))
        return JSONResponse({"recipe": table})

    async def api_export(self, request: Request):
        """Write the aggregate in a private folder with the io registry, stream it, delete."""
        try:
            data = await self._json(request)
            suffix = str(data.get("format", "")).lower()
            if suffix not in ff_io.WRITERS:
                raise FiberfillError(
                    f"format {suffix or '(none)'!r} is unknown; "
                    f"known formats: {', '.join(sorted(ff_io.WRITERS))}"
                )
            req = self.request(data.get("settings"))
            async with self._http_job():
                agg, shape, grid = await self._run(self.fills, self.aggregate, req)
                await self._run(self.measurer, self.measures, req, agg, shape, grid)
                opts = lib.export_options(suffix, req["args"], shape)
                folder = Path(tempfile.mkdtemp(prefix="export-", dir=self.folder))
                stem = f"fiberfill-{Path(req['spec']).stem.replace('builtin:', '')}"
                path = folder / f"{stem}-{agg.params['seed']}{suffix}"
                try:
                    await self._run(self.fills, lambda: ff_io.write(agg, path, **opts))
                except BaseException:
                    shutil.rmtree(folder, ignore_errors=True)
                    raise
        except FiberfillError as exc:
            return _error_json(str(exc))
        files = [p for p in folder.iterdir() if p.is_file()]
        cleanup = BackgroundTask(shutil.rmtree, folder, ignore_errors=True)
        if len(files) == 1:
            return FileResponse(path, filename=path.name, background=cleanup,
                                media_type="application/octet-stream")  # fmt: skip
        # Formats with side files (Mitsuba's curves text) come as one zip.
        zpath = folder.with_suffix(".zip")
        with zipfile.ZipFile(zpath, "w", zipfile.ZIP_DEFLATED) as z:
            for p in files:
                z.write(p, p.name)
        shutil.rmtree(folder, ignore_errors=True)
        return FileResponse(zpath, filename=path.stem + suffix.replace(".", "-") + ".zip",
                            background=BackgroundTask(zpath.unlink, missing_ok=True),
                            media_type="application/zip")  # fmt: skip

    async def api_upload(self, request: Request):
        """A mesh file in the body (``?name=`` gives only its suffix and label), to memory
        and then a file the server names in its private folder."""
        limit = lib.LIMITS["upload_bytes"]
        declared = request.headers.get("content-length")
        too_big = _error_json(f"upload is larger than the studio's limit of {limit >> 20} MiB", 413)
        if declared is not None and (not declared.isdigit() or int(declared) > limit):
            return too_big
        name = Path(request.query_params.get("name", "mesh.obj")).name
        suffix = Path(name).suffix.lower()
        if suffix not in MESH_SUFFIXES:
            return _error_json(
                f"mesh {name!r} has suffix {suffix or '(none)'!r}; "
                f"the studio reads {', '.join(MESH_SUFFIXES)}"
            )
        chunks, size = [], 0
        async for chunk in request.stream():
            size += len(chunk)
            if size > limit:
                return too_big
            chunks.append(chunk)
        token = secrets.token_hex(8)
        path = self.folder / f"upload-{token}{suffix}"
        path.write_bytes(b"".join(chunks))
        del chunks
        try:
            from ..shapes import load_mesh

            async with self._http_job():
                await self._run(self.fills, load_mesh, path)
        except FiberfillError as exc:
            path.unlink(missing_ok=True)
            return _error_json(str(exc))
        except Exception as exc:  # trimesh raises many kinds on a broken file
            path.unlink(missing_ok=True)
            return _error_json(f"cannot read mesh {name!r}: {type(exc).__name__}")
        old = list(self.uploads)
        self.uploads.get(token, lambda: (path, name))
        for t in old:  # the LRU dropped one: delete its file
            if t not in self.uploads:
                Path(self.folder / f"upload-{t}").unlink(missing_ok=True)
        return JSONResponse({"shape": f"upload:{token}", "name": name, "bytes": size})

    async def api_render(self, request: Request):
        """Mitsuba's render of the current view: ``{settings, camera, width, height, samples}``."""
        from ..render.camera import Camera

        if self.rendering:
            return _error_json("a render is running; wait for it to finish", 429)
        try:
            data = await self._json(request)
            req = self.request(data.get("settings"))
            w, h, spp = (_whole(data.get(k, d), k) for k, d in
                         (("width", 640), ("height", 480), ("samples", 32)))  # fmt: skip
            if w * h > lib.LIMITS["render_pixels"] or spp > lib.LIMITS["render_samples"]:
                raise FiberfillError(
                    f"render of {w}x{h} at {spp} samples; the studio renders at most "
                    f"{lib.LIMITS['render_pixels']} pixels at {lib.LIMITS['render_samples']}"
                )
            cam = data.get("camera") or {}
            try:
                camera = Camera(
                    tuple(float(v) for v in cam["origin"]),
                    tuple(float(v) for v in cam["target"]),
                    tuple(float(v) for v in cam["up"]),
                    float(cam["fov"]),
                    w,
                    h,
                )
            except (KeyError, TypeError, ValueError):
                msg = "camera needs origin, target, up (3 numbers each) and fov"
                raise FiberfillError(msg) from None
            if not all(np.isfinite(camera.origin + camera.target + camera.up + (camera.fov,))):
                raise FiberfillError("camera values must be finite numbers")
            agg, shape, _ = await self._run(self.fills, self.aggregate, req)
            self.rendering = True
            try:
                png = await self._run(self.renders, _render_png, agg, camera, spp,
                                      bool(data.get("ghost")))  # fmt: skip
            finally:
                self.rendering = False
        except FiberfillError as exc:
            return _error_json(str(exc))
        return Response(png, media_type="image/png")

    async def ws_fill(self, ws: WebSocket):
        """Fills for one page: the newest change supersedes a running one."""
        if self.clients >= lib.LIMITS["clients"]:
            await ws.accept()
            await ws.send_json({"type": "error", "id": None, "message":
                                f"fiberfill: error: {self.clients} studio pages are open; "
                                f"the studio serves at most {lib.LIMITS['clients']}"})  # fmt: skip
            await ws.close()
            return
        self.clients += 1
        await ws.accept()
        loop = asyncio.get_running_loop()
        state = {"latest": None, "pending": None}
        wake = asyncio.Event()

        async def receive():
            while True:
                try:
                    msg = await ws.receive_json()
                except (ValueError, KeyError):
                    msg = "fiberfill: error: message is not JSON"
                    await ws.send_json({"type": "error", "id": None, "message": msg})
                    continue
                if isinstance(msg, dict) and msg.get("type") == "fill":
                    state["latest"] = msg.get("id")
                    state["pending"] = msg
                    wake.set()

        def job(fill_id, req, progress):
            agg, shape, grid = self.aggregate(req, progress)
            if state["latest"] != fill_id:
                return None
            return agg, shape, grid, self.geometry(fill_id, req, agg, shape, grid)

        measuring = [None]

        async def measure(fill_id, req, agg, shape, grid):
            """Measures after the redraw, in their own worker; a newer fill drops them."""
            await asyncio.sleep(0)
            if state["latest"] != fill_id:
                return
            measures = await loop.run_in_executor(self.measurer, self.measures, req, agg, shape,
                                                  grid)  # fmt: skip
            if state["latest"] == fill_id:
                await ws.send_json({"type": "measures", "id": fill_id,
                                    "measures": json_safe(measures)})  # fmt: skip

        async def work():
            while True:
                await wake.wait()
                wake.clear()
                msg, state["pending"] = state["pending"], None
                if msg is None:
                    continue
                fill_id = msg.get("id")
                # A fill that ends within 0.1 s sends no progress: its fibers come next.
                last = [time.monotonic(), False]

                def progress(stage, fraction, fill_id=fill_id, last=last):
                    # A grid is built once and serves the next settings too: let it finish.
                    if state["latest"] != fill_id and stage != "grid":
                        raise _Superseded
                    now = time.monotonic()
                    if now - last[0] > 0.1 or (fraction >= 1 and last[1]):
                        last[0], last[1] = now, True
                        asyncio.run_coroutine_threadsafe(
                            ws.send_json({"type": "progress", "id": fill_id, "stage": stage,
                                          "fraction": float(fraction)}), loop)  # fmt: skip

                try:
                    req = self.request(msg.get("settings"))
                    # The fibers first, in one binary message; the measures follow.
                    done = await loop.run_in_executor(self.fills, job, fill_id, req, progress)
                    if done is None or state["latest"] != fill_id:
                        continue  # superseded while it ran: never shown late
                    agg, shape, grid, data = done
                    await ws.send_bytes(data)
                    measuring[0] = asyncio.ensure_future(measure(fill_id, req, agg, shape, grid))
                except _Superseded:
                    continue
                except FiberfillError as exc:
                    await ws.send_json({"type": "error", "id": fill_id,
                                        "message": f"fiberfill: error: {exc}"})  # fmt: skip
                except MemoryError:
                    await ws.send_json(
                        {
                            "type": "error",
                            "id": fill_id,
                            "message": "fiberfill: error: out of memory; ask for fewer fibers",
                        }
                    )

        tasks = [asyncio.ensure_future(receive()), asyncio.ensure_future(work())]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_EXCEPTION)
            for t in done:
                exc = t.exception()
                if exc is not None and not isinstance(exc, WebSocketDisconnect | RuntimeError):
                    log.exception("studio websocket ended", exc_info=exc)
        finally:
            state["latest"] = object()  # cancels a running fill at its next progress call
            for t in [*tasks, measuring[0]]:
                if t is not None:
                    t.cancel()
            self.clients -= 1
            try:
                await ws.close()
            except (WebSocketDisconnect, RuntimeError):
                pass  # the browser had gone, or the socket was closed already
            except Exception:  # anything else is a bug somewhere; the socket is done with
                log.warning("closing the studio websocket failed", exc_info=True)


def _whole(value, what) -> int:
    try:
        out = int(value)
    except (TypeError, ValueError):
        raise FiberfillError(f"{what} is {value!r}; it must be a whole number") from None
    if out <= 0 or out != value and not isinstance(value, str):
        raise FiberfillError(f"{what} is {value!r}; it must be a whole number > 0")
    return out


def _render_png(agg, camera, samples, ghost) -> bytes:
    from PIL import Image

    from ..io.mitsuba import ghost_mesh
    from ..render.mitsuba import render_image

    ghost = ghost and ghost_mesh(agg) is not None  # built-in shapes have no mesh to show
    result = render_image(agg, camera=camera, width=camera.width, height=camera.height,
                          samples=samples, ghost=ghost)  # fmt: skip
    buf = _bytesio.BytesIO()
    Image.fromarray(result.image).save(buf, format="PNG")
    return buf.getvalue()


def _kinds_toml(req) -> str:
    """A one-kind recipe of the panel's crimp, length, vertices and radius (or the
    shipped recipe's own text)."""
    from importlib import resources

    args = req["args"]
    if args.recipe:
        return (resources.files("fiberfill") / "recipes" / f"{args.recipe}.toml").read_text("utf-8")
    (k,) = _kinds(req["kwargs"])  # the library's defaults filled in
    c, ln = k.crimp, k.length
    crimp = c.name if c.name != "custom" else {"phi": [c.phi_min, c.phi_max],
                                               "theta": [c.theta_min, c.theta_max]}  # fmt: skip
    length = ln.a if ln.kind == "constant" else [ln.a, ln.b]
    kind = {"name": "fiber", "proportion": 1.0, "crimp": crimp, "length": length,
            "vertices": k.n_vertices, "radius": k.radius}  # fmt: skip
    return lib.mixture_toml({"name": "studio-recipe", "kind": [kind]})


def _attachment(name: str) -> dict:
    return {"content-disposition": f'attachment; filename="{name}"'}


def _kinds(kwargs):
    """The fiber kinds a fill of these keywords uses (the library's defaults included)."""
    from ..pipeline import fiber_kinds

    return fiber_kinds(kwargs["kinds"], crimp=kwargs["crimp"], length=kwargs["length"],
                       n_vertices=kwargs["n_vertices"], radius=kwargs["radius"])  # fmt: skip
