"""The studio's HTTP routes (``HttpRoutes``, a part of ``server.Studio``): the page, the
schema, the ghost, the command line, exports, recipes, uploads and renders. Each request is
bounded by ``_library.LIMITS`` and answered with one line on a bad input."""

from __future__ import annotations

import asyncio
import contextlib
import io as _bytesio
import logging
import secrets
import shutil
import tempfile
import tomllib
import zipfile
from pathlib import Path

import numpy as np
from starlette.background import BackgroundTask
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response

from .. import io as ff_io
from .. import workflow
from .._util import FiberfillError
from . import _library as lib

log = logging.getLogger(__name__)

STATIC = Path(__file__).parent / "static"

#: Mesh suffixes an upload may have (what ``shapes.load_mesh`` reads).
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb")


#: How long ``?wait=frame``'s image waits for the first frame before it gives up.
FRAME_WAIT_SECONDS = 120
#: A 1x1 transparent GIF: the answer to that image.
_PIXEL = bytes.fromhex(
    "47494638396101000100800000000000ffffff21f90401000000002c000000000100010000020144003b"
)


def _frame_token(value) -> str:
    if not (isinstance(value, str) and 16 <= len(value) <= 64 and value.isalnum()
            and all(c in "0123456789abcdef" for c in value)):  # fmt: skip
        raise FiberfillError(f"frame token {str(value)[:80]!r} is not 16 to 64 hex digits")
    return value


def _error_json(message: str, status: int = 400) -> JSONResponse:
    return JSONResponse({"error": f"fiberfill: error: {message}"}, status_code=status)


def _refused(exc: FiberfillError) -> JSONResponse:
    return _error_json(str(exc), getattr(exc, "status", 400))


class HttpRoutes:
    """The HTTP handlers of ``server.Studio`` (they read its pools, uploads and limits)."""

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
            return _refused(exc)
        return Response(data, media_type="application/octet-stream")

    async def api_frame_wait(self, request: Request):
        """``?wait=frame``: the page adds an image of this URL before its load event, and
        the answer comes once the page says its first frame is drawn (``api_frame_drawn``),
        so the load event, and ``chromium --headless --screenshot``, wait for the fibers."""
        try:
            event = self.frame_waits.get(_frame_token(request.query_params.get("token")),
                                         asyncio.Event)  # fmt: skip
        except FiberfillError as exc:
            return _refused(exc)
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(event.wait(), FRAME_WAIT_SECONDS)
        return Response(_PIXEL, media_type="image/gif", headers={"cache-control": "no-store"})

    async def api_frame_drawn(self, request: Request):
        """The page's first frame is drawn: the image of ``api_frame_wait`` loads."""
        try:
            token = _frame_token((await self._json(request)).get("token"))
        except FiberfillError as exc:
            return _refused(exc)
        self.frame_waits.get(token, asyncio.Event).set()  # the image may ask after this
        return Response(status_code=204)

    async def _json(self, request: Request) -> dict:
        """The body as a JSON object, its size checked as it is read (413 beyond the
        limit, with Content-Length or chunked) and its depth before it is parsed."""
        limit = lib.LIMITS["json_bytes"]
        declared = request.headers.get("content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > limit):
            raise lib.RequestTooLarge(f"request of {declared} bytes; the studio takes {limit}")
        chunks, size = [], 0
        async for chunk in request.stream():
            size += len(chunk)
            if size > limit:
                raise lib.RequestTooLarge(
                    f"request is over {limit} bytes; the studio takes {limit}"
                )
            chunks.append(chunk)
        data = lib.load_json(b"".join(chunks))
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
            return _refused(exc)
        return JSONResponse({"command": req["command"], "recipe_file": req["recipe_file"]})

    async def api_recipe(self, request: Request):
        """The current fiber kinds as a recipe TOML file (a download)."""
        try:
            req = self.request((await self._json(request)).get("settings"))
            text = req["recipe_text"] or _kinds_toml(req)
        except FiberfillError as exc:
            return _refused(exc)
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
            return _refused(exc)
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
            if suffix in ff_io.TUBE_SUFFIXES:  # the tube mesh's memory, before the fill
                workflow.check_tube_cost(req["args"], req["kwargs"]["kinds"])
            async with self._http_job():
                agg, shape, _, measure = await self._run(self.fills, self.aggregate, req)
                await self._run(self.measurer, measure)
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
            return _refused(exc)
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
            # The client named the mesh; the server's own path is never shown to it.
            message = str(exc).replace(str(path), name).replace(str(self.folder), "(studio)")
            return _error_json(message, getattr(exc, "status", 400))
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
        from .. import settings
        from ..render import LOOKS, Camera, look

        if self.rendering:
            return _error_json("a render is running; wait for it to finish", 429)
        try:
            data = await self._json(request)
            req = self.request(data.get("settings"))
            name = data.get("look") or settings.default("look", "render")
            if name not in LOOKS:
                raise FiberfillError(f"look is {name!r}; the studio renders {', '.join(LOOKS)}")
            # Empty samples: the look's own, as fiberfill render takes them.
            samples = data.get("samples") or look(name).samples
            w, h, spp = (_whole(data.get(k) or d, k) for k, d in
                         (("width", 640), ("height", 480), ("samples", samples)))  # fmt: skip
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
            agg, *_ = await self._run(self.fills, self.aggregate, req)
            self.rendering = True
            try:
                png = await self._run(self.renders, _render_png, agg, camera, spp,
                                      bool(data.get("ghost")), name)  # fmt: skip
            finally:
                self.rendering = False
        except FiberfillError as exc:
            return _refused(exc)
        return Response(png, media_type="image/png")


def _whole(value, what) -> int:
    try:
        out = int(value)
    except (TypeError, ValueError):
        raise FiberfillError(f"{what} is {value!r}; it must be a whole number") from None
    if out <= 0 or out != value and not isinstance(value, str):
        raise FiberfillError(f"{what} is {value!r}; it must be a whole number > 0")
    return out


def _render_png(agg, camera, samples, ghost, look) -> bytes:
    """The view rendered in a look by the library's render entry point
    (``render.render_look``, the scene builder ``fiberfill render`` uses)."""
    from PIL import Image

    from ..io.mitsuba import ghost_mesh
    from ..render import render_look

    ghost = ghost and ghost_mesh(agg) is not None  # built-in shapes have no mesh to show
    result = render_look(agg, look, camera=camera, samples=samples, ghost=ghost)
    buf = _bytesio.BytesIO()
    Image.fromarray(result.image).save(buf, format="PNG")
    return buf.getvalue()


def _kinds_toml(req) -> str:
    """A one-kind recipe of the panel's crimp, length, vertices and radius (or the
    shipped recipe's own text)."""
    from importlib import resources

    from ..beyond.mixture import size_entry

    args = req["args"]
    if args.recipe:
        return (resources.files("fiberfill") / "recipes" / f"{args.recipe}.toml").read_text("utf-8")
    (k,) = lib.fill_kinds(req["kwargs"])  # the library's defaults filled in
    c, ln = k.crimp, k.length
    crimp = c.name if c.name != "custom" else {"phi": [c.phi_min, c.phi_max],
                                               "theta": [c.theta_min, c.theta_max]}  # fmt: skip
    kind = {"name": "fiber", "proportion": 1.0, "crimp": crimp, "length": size_entry(ln),
            "vertices": k.n_vertices, "radius": size_entry(k.radius)}  # fmt: skip
    return lib.mixture_toml({"name": "studio-recipe", "kind": [kind]})


def _attachment(name: str) -> dict:
    return {"content-disposition": f'attachment; filename="{name}"'}
