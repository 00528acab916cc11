"""fiberfill studio's server without a browser: safety, settings, exports, the command line."""

import asyncio
import io
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("starlette", reason="the studio extra (starlette) is not installed")
pytest.importorskip("httpx", reason="starlette's TestClient needs httpx")
from conftest import mesh_path  # noqa: E402

with warnings.catch_warnings():  # Starlette 1.x would rather have httpx2; httpx works
    warnings.simplefilter("ignore")
    from starlette.testclient import TestClient  # noqa: E402
from starlette.websockets import WebSocketDisconnect  # noqa: E402

import fiberfill as ff  # noqa: E402
from fiberfill import cli  # noqa: E402
from fiberfill.studio import _library as lib  # noqa: E402
from fiberfill.studio.server import Studio  # noqa: E402

ORIGIN = {"origin": "http://testserver"}


@pytest.fixture(scope="module")
def studio():
    s = Studio("builtin:sphere", hosts={"testserver"})
    yield s
    s.close()
    assert not s.folder.exists()


@pytest.fixture(scope="module")
def client(studio):
    with TestClient(studio.app) as c:
        yield c


def settings(**args):
    shape = args.pop("shape", "start")
    mixture = args.pop("mixture", None)
    return {"shape": shape, "args": {"seed": 7, "count": 128} | args, "mixture": mixture}


def receive(ws):
    """The next geometry header or error, skipping progress messages."""
    while True:
        msg = ws.receive()
        if msg.get("bytes"):
            data = msg["bytes"]
            return json.loads(data[4 : 4 + int.from_bytes(data[:4], "little")])
        if "text" not in msg:
            raise AssertionError(f"websocket closed: {msg}")
        out = json.loads(msg["text"])
        if out["type"] != "progress":
            return out


def post(client, url, body, **kw):
    return client.post(url, content=json.dumps(body), headers=ORIGIN | kw.pop("headers", {}))


# ---- Host and Origin ---------------------------------------------------------------


@pytest.mark.parametrize("url", ["/", "/api/schema", "/static/studio.js", "/viewer/viewer.js"])
def test_own_host_is_served_and_a_foreign_host_gets_403(client, url):
    assert client.get(url).status_code == 200
    assert client.get(url, headers={"host": "evil.example:8765"}).status_code == 403
    # DNS rebinding: a foreign name resolving to 127.0.0.1 still carries its own Host.
    assert client.get(url, headers={"host": "127.0.0.1.evil.example"}).status_code == 403


def test_foreign_origin_gets_403_on_http(client):
    r = post(client, "/api/command", {"settings": settings()},
             headers={"origin": "http://evil.example"})  # fmt: skip
    assert r.status_code == 403
    assert post(client, "/api/command", {"settings": settings()}).status_code == 200


def test_foreign_origin_or_host_cannot_open_the_websocket(client):
    for headers in ({"origin": "http://evil.example"}, {"host": "evil.example"}):
        with pytest.raises(WebSocketDisconnect) as err:
            with client.websocket_connect("/ws", headers=headers) as ws:
                ws.receive_text()
        assert err.value.code == 1008
    with client.websocket_connect("/ws", headers=ORIGIN) as ws:
        ws.send_text(json.dumps({"type": "fill", "id": 1, "settings": settings()}))
        header = receive(ws)
        assert header["type"] == "geometry" and header["id"] == 1 and header["fibers"] == 128


def test_closing_the_websocket_logs_only_the_unexpected(client, monkeypatch, caplog):
    """A browser that has gone (the usual end) closes quietly; any other error on the close
    is logged with its traceback, not swallowed."""
    from starlette.websockets import WebSocket

    logger = "fiberfill.studio.page"
    with caplog.at_level("WARNING", logger=logger):
        with client.websocket_connect("/ws", headers=ORIGIN):
            pass
    assert not [r for r in caplog.records if r.name == logger]

    async def broken(self, *args, **kwargs):
        raise ZeroDivisionError("broken on purpose")

    monkeypatch.setattr(WebSocket, "close", broken)
    with caplog.at_level("WARNING", logger=logger):
        with client.websocket_connect("/ws", headers=ORIGIN):
            pass
    (record,) = [r for r in caplog.records if r.name == logger]
    assert "closing the studio websocket failed" in record.getMessage()
    assert record.exc_info[0] is ZeroDivisionError


# ---- bounded cost and one-line messages --------------------------------------------


def test_upload_over_the_limit_gets_413_and_the_server_keeps_serving(client, monkeypatch):
    monkeypatch.setitem(lib.LIMITS, "upload_bytes", 1000)
    r = client.post("/api/upload?name=big.obj", content=b"v 0 0 0\n" * 200, headers=ORIGIN)
    assert r.status_code == 413 and "limit" in r.json()["error"]
    assert client.get("/api/schema").status_code == 200


@pytest.mark.parametrize("url", ["/api/command", "/api/recipe-table"])
@pytest.mark.parametrize("chunked", [False, True], ids=["content-length", "chunked"])
def test_a_json_body_over_the_limit_gets_413_while_it_is_read(client, monkeypatch, url, chunked):
    """Issue 25, item 8: the body is counted as it arrives, not read whole and then refused."""
    read = []

    def body():
        for _ in range(64):
            read.append(1)
            yield b" " * 65536

    monkeypatch.setitem(lib.LIMITS, "json_bytes", 100_000)
    content = body() if chunked else b" " * 200_000
    r = client.post(url, content=content, headers=ORIGIN)
    assert r.status_code == 413 and "100000" in r.json()["error"], r.text
    assert client.get("/api/schema").status_code == 200


def test_deeply_nested_json_is_one_400_and_over_the_websocket_one_message(client):
    """Issue 25, item 14: 100,000-deep nesting was a 500 with a RecursionError."""
    deep = "[" * 100_000 + "]" * 100_000
    r = client.post("/api/command", content=deep, headers=ORIGIN)
    assert r.status_code == 400 and "nested 100000 deep" in r.json()["error"], r.text
    shallow = json.dumps({"settings": settings(), "x": [[["a[[[[[[b"]]]})
    assert post(client, "/api/command", json.loads(shallow)).status_code == 200
    with client.websocket_connect("/ws", headers=ORIGIN) as ws:
        ws.send_text(deep)
        msg = json.loads(ws.receive_text())
        assert msg["type"] == "error" and "nested" in msg["message"], msg
        ws.send_text(json.dumps({"type": "fill", "id": 1, "settings": settings(count=16)}))
        assert receive(ws)["type"] == "geometry"


@pytest.mark.parametrize("body", [b"v 0 0 0\n", b"\xff\xfe garbage", b"f 1 2 3\n"])
def test_an_upload_error_never_shows_the_servers_path(client, studio, body):
    r = client.post("/api/upload?name=mine.obj", content=body, headers=ORIGIN)
    assert r.status_code == 400, r.text
    error = r.json()["error"]
    assert str(studio.folder) not in error and "upload-" not in error, error
    assert "tmp" not in error.lower().replace("mine.obj", ""), error


def test_a_gap_wider_than_the_shape_is_refused_before_the_fill(client):
    """Issue 25, item 6: gap 100 in the 50-unit sphere held the fill worker for minutes."""
    with client.websocket_connect("/ws", headers=ORIGIN) as ws:
        case = settings(count="20000", no_overlap=True, gap="100")
        ws.send_text(json.dumps({"type": "fill", "id": 1, "settings": case}))
        msg = receive(ws)
        assert msg["type"] == "error" and "largest side" in msg["message"], msg


def test_upload_is_stored_under_a_name_the_server_chooses(client, studio):
    data = mesh_path("stanford-bunny-closed-3k.off").read_bytes()
    r = client.post("/api/upload?name=../../etc/x.off", content=data, headers=ORIGIN)
    assert r.status_code == 200, r.text
    token = r.json()["shape"]
    path, _ = studio.uploads.get(token.split(":", 1)[1])
    assert path.parent == studio.folder and re.fullmatch(r"upload-[0-9a-f]{16}\.off", path.name)
    assert not Path("/etc/x.off").exists()
    r = post(client, "/api/command", {"settings": settings(shape=token, scale_to=50)})
    assert r.json()["command"].startswith("fiberfill fill x.off --count 128 --scale-to 50 --seed 7")
    r = client.post("/api/upload?name=notes.txt", content=b"hello", headers=ORIGIN)
    assert r.status_code == 400 and "suffix" in r.json()["error"]
    r = client.post("/api/upload?name=broken.obj", content=b"not a mesh", headers=ORIGIN)
    assert r.status_code == 400 and r.json()["error"].startswith("fiberfill: error:")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ({"count": "many"}, "'many' is not a whole number"),
        ({"gap": "nan"}, "'nan' is not a finite number"),
        ({"count": 10**7}, "the studio takes at most 200000"),
        ({"resolution": 4096}, "the studio takes at most 256"),
        ({"crimp": "t2d", "phi": "0 10"}, "give either --crimp PRESET or --phi/--theta"),
        ({"length": "1 2 3"}, "--length takes 1 or 2 values"),
        ({"fill": 0.01, "density": 0.1, "count": ""}, "give one of -n, --fill, --density"),
        ({"misfit": "explode"}, "invalid choice: 'explode'"),
        ({"output": "/tmp/x.npz"}, "'output' is not a fill option the studio shows"),
        ({"recipe": "/etc/passwd"}, "is not a shipped recipe"),
        ({"fill": 0.9, "count": ""}, "fibers; the studio takes at most 200000"),
    ],
)
def test_bad_values_get_the_command_lines_one_line_message(client, args, message):
    with client.websocket_connect("/ws", headers=ORIGIN) as ws:
        ws.send_text(json.dumps({"type": "fill", "id": 5, "settings": settings(**args)}))
        msg = receive(ws)
    assert msg["type"] == "error" and msg["id"] == 5
    assert msg["message"].startswith("fiberfill: error: ") and "\n" not in msg["message"]
    assert message in msg["message"]


def test_min_greater_than_max_is_the_librarys_message(client):
    with client.websocket_connect("/ws", headers=ORIGIN) as ws:
        ws.send_text(json.dumps({"type": "fill", "id": 1, "settings": settings(length="15 5")}))
        msg = receive(ws)
    assert msg["type"] == "error"
    with pytest.raises(ff.FiberfillError) as err:
        ff.Lengths.of((15.0, 5.0))
    assert str(err.value) in msg["message"]


def test_queued_exports_are_bounded(client, monkeypatch):
    monkeypatch.setitem(lib.LIMITS, "http_jobs", 0)
    r = post(client, "/api/export", {"settings": settings(), "format": ".npz"})
    assert r.status_code == 400 and "queues at most 0" in r.json()["error"]


def test_a_client_named_shape_path_is_refused(client):
    r = post(client, "/api/command", {"settings": settings(shape="/etc/passwd")})
    assert r.status_code == 400 and "neither a built-in shape" in r.json()["error"]


def test_render_size_beyond_the_limit_is_refused(client):
    cam = {"origin": [0, 0, 100], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 30}
    r = post(client, "/api/render", {"settings": settings(), "camera": cam, "width": 8000,
                                     "height": 8000})  # fmt: skip
    assert r.status_code == 400 and "at most" in r.json()["error"]


def test_render_is_fiberfill_renders_default(client, tmp_path):
    """The render button, no look or samples given, renders as ``fiberfill render`` does by
    default (its look, the look's samples, the library's one scene builder): the same
    pixels for the same aggregate and camera."""
    default = ff.settings.default("look", "render")
    assert client.get("/api/schema").json()["render"]["look"] == default
    cam = {"origin": [0, 0, 100], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 30}
    body = {"settings": settings(count=16), "camera": cam, "width": 32, "height": 24}
    bad = post(client, "/api/render", body | {"look": "bogus"})
    assert bad.status_code == 400 and "the studio renders studio, floor, macro, flat" in bad.text
    pytest.importorskip("mitsuba")
    ok = post(client, "/api/render", body)
    assert ok.status_code == 200 and ok.content[:4] == b"\x89PNG"
    npz = tmp_path / "a.npz"
    npz.write_bytes(post(client, "/api/export", body | {"format": ".npz"}).content)
    png = tmp_path / "cli.png"
    argv = ["render", str(npz), "-o", str(png), "--width", "32", "--height", "24", "-q",
            "--camera", "0", "0", "100", "--target", "0", "0", "0", "--fov", "30"]  # fmt: skip
    assert cli.main(argv) == 0
    from PIL import Image

    studio_img = np.asarray(Image.open(io.BytesIO(ok.content)).convert("RGB"), np.int16)
    cli_img = np.asarray(Image.open(png).convert("RGB"), np.int16)
    assert studio_img.shape == cli_img.shape and studio_img.std() > 1
    # The same pixels. (Before render.mitsuba.load_scene turned Mitsuba's mesh merging off,
    # its lights came in an order that changed between loads, and in about one run of ten
    # the fibers' pixels differed.)
    diff = np.abs(studio_img - cli_img).max(axis=2)
    assert diff.max() <= 1, (diff.max(), (diff > 1).mean())


# ---- the panel comes from the parser ------------------------------------------------


def test_schema_is_the_settings_schema_with_the_librarys_defaults():
    from fiberfill import settings as schema_module
    from fiberfill.beyond.contact import ContactParams
    from fiberfill.fit import FitParams
    from fiberfill.pipeline import DEFAULT_COUNT
    from fiberfill.sdf import DEFAULT_RESOLUTION

    schema = lib.schema()
    assert schema["fields"] == schema_module.panel()
    by = {f["dest"]: f for f in schema["fields"]}
    kind = ff.FiberKind()
    assert by["count"]["default"] == DEFAULT_COUNT
    assert by["resolution"]["default"] == DEFAULT_RESOLUTION
    assert by["vertices"]["default"] == kind.n_vertices
    assert by["radius"]["default"] == kind.radius
    assert by["length"]["default"] == kind.length.a
    assert by["crimp"]["default"] == kind.crimp.name
    assert by["gap"]["default"] == ContactParams().gap
    assert by["schedule"]["default"] == list(FitParams().schedule)
    assert by["misfit"]["default"] == FitParams().misfit
    assert schema["kind_defaults"]["crimp"] == kind.crimp.name
    # Each shown default, sent back as the page sends it, parses to itself.
    for f in schema["fields"]:
        if f["default"] in (None, False) or f["dest"] == "crimp":
            continue
        args = lib.parse_settings(lib.settings_argv({f["dest"]: f["default"]}))
        wanted = f["default"]
        if f["nargs"] and not isinstance(wanted, list):
            wanted = [wanted]  # one value of a list setting (the length)
        assert getattr(args, f["dest"]) == wanted, f["dest"]
    wanted = {"count", "crimp", "phi", "theta", "seed", "schedule", "misfit", "fuzz", "gap"}
    assert {f["dest"] for f in schema["fields"]} >= wanted
    assert schema["formats"] == dict(ff.io.FORMATS)
    assert set(schema["presets"]) == set(ff.PRESETS)
    assert set(schema["recipes"]) == set(ff.recipe_names())


# ---- the command line writes the same aggregate -------------------------------------


def _same(a, b):
    for name in ("points", "counts", "radii", "lengths", "kinds"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert x.dtype == y.dtype and np.array_equal(x, y), name
    assert a.params["seed"] == b.params["seed"]


#: Measures that time the run or say where the grid came from, not what was filled.
RUN_FACTS = {"t1", "t2", "grid_cached"}


def _same_measures(studio, cli_measures):
    """The studio's measures are the command line's to the last digit (timings aside)."""
    keep = lambda m: {k: v for k, v in m.items()  # noqa: E731
                      if k not in RUN_FACTS and not k.endswith("_seconds")}  # fmt: skip
    a, b = keep(studio), keep(cli_measures)
    assert "vertex_containment" in a and "uniformity_cv" in a and "surface_coverage" in a
    assert a == b, {k: (a.get(k), b.get(k)) for k in a.keys() | b.keys() if a.get(k) != b.get(k)}


@pytest.mark.parametrize(
    "case",
    [
        settings(),
        settings(
            crimp="",
            phi="0 36",
            theta="0 10.8",
            length="5 15",
            vertices=24,
            schedule="2 1",
            misfit="drop",
            fuzz="0.1 2",
            radius=0.1,
        ),  # fmt: skip
        settings(recipe="house-dust", count=200),
        settings(shape="builtin:torus", fill="0.001", count="", no_overlap=True, radius=0.2),
        settings(
            mixture={
                "name": "mine",
                "kind": [
                    {
                        "name": "a",
                        "proportion": 2,
                        "crimp": "t1g",
                        "length": [4.0, 9.0],
                        "radius": 0.05,
                        "color": [0.2, 0.3, 0.4],
                    },
                    {
                        "name": "b",
                        "proportion": 1,
                        "crimp": {"phi": [0, 20], "theta": [0, 5]},
                        "length": {"median": 6.0, "sigma": 0.3, "min": 2.0, "max": 12.0},
                        "vertices": 16,
                    },
                ],
            }
        ),  # fmt: skip
    ],
    ids=["default", "ranges", "recipe", "fraction-no-overlap", "mixture"],
)
def test_command_line_gives_the_same_aggregate_bit_for_bit(client, tmp_path, case):
    r = post(client, "/api/export", {"settings": case, "format": ".npz"})
    assert r.status_code == 200, r.text
    (tmp_path / "studio.npz").write_bytes(r.content)
    studio_agg = ff.read(tmp_path / "studio.npz")
    cmd = post(client, "/api/command", {"settings": case}).json()
    argv = shlex.split(cmd["command"])
    assert argv[:2] == ["fiberfill", "fill"]
    if cmd["recipe_file"]:
        toml = post(client, "/api/recipe", {"settings": case})
        (tmp_path / cmd["recipe_file"]).write_bytes(toml.content)
        argv = [str(tmp_path / a) if a == cmd["recipe_file"] else a for a in argv]
    assert cli.main([*argv[1:], "-q", "-o", str(tmp_path / "cli.npz")]) == 0
    cli_agg = ff.read(tmp_path / "cli.npz")
    _same(studio_agg, cli_agg)
    _same_measures(studio_agg.measures, cli_agg.measures)


def test_measures_over_the_websocket_are_the_command_lines(client, studio, tmp_path):
    """A mesh (fast measures read its fitting grid) and a built-in shape (exact distance):
    the measures the page shows are what ``fiberfill fill`` prints, digit for digit."""
    bunny = mesh_path("stanford-bunny-closed-3k.off")
    r = client.post("/api/upload?name=bunny.off", content=bunny.read_bytes(), headers=ORIGIN)
    for case in (settings(shape=r.json()["shape"], scale_to=50, resolution=48), settings()):
        with client.websocket_connect("/ws", headers=ORIGIN) as ws:
            ws.send_text(json.dumps({"type": "fill", "id": 1, "settings": case}))
            while "measures" not in (msg := ws.receive()).get("text", ""):
                pass
        shown = json.loads(msg["text"])["measures"]
        argv = shlex.split(post(client, "/api/command", {"settings": case}).json()["command"])
        argv[2] = str(bunny) if argv[2] == "bunny.off" else argv[2]
        out = tmp_path / "cli.npz"
        assert cli.main([*argv[1:], "-q", "-o", str(out)]) == 0
        _same_measures(shown, ff.read(out).measures)


def test_recipe_toml_loads_back_to_the_same_aggregate(client, tmp_path):
    case = settings(crimp="t1g", length="4 12", radius=0.08)
    toml = post(client, "/api/recipe", {"settings": case})
    assert toml.status_code == 200
    (tmp_path / "r.toml").write_bytes(toml.content)
    recipe = ff.load_recipe(tmp_path / "r.toml")
    assert recipe.kinds[0].crimp.name == "t1g" and recipe.kinds[0].radius == 0.08
    a = ff.fill(ff.builtin("sphere"), 128, kinds=recipe.kinds, rng=7, measures="none")
    r = post(client, "/api/export", {"settings": case, "format": ".npz"})
    (tmp_path / "s.npz").write_bytes(r.content)
    b = ff.read(tmp_path / "s.npz")
    assert np.array_equal(a.points, b.points)
    table = post(client, "/api/recipe-table", {"text": toml.text}).json()["recipe"]
    assert table["kind"][0]["crimp"] == "t1g"
    bad = post(client, "/api/recipe-table", {"text": "[[kind]]\nproportion = -1\n"})
    assert bad.status_code == 400 and "proportion" in bad.json()["error"]


# ---- exports: every fill -o format, from a private folder -------------------------------


def test_every_fill_output_format_downloads(client, studio):
    for suffix in sorted(ff.io.WRITERS):
        # A voxel image at the default voxel size (a fifth of the radius) of a 50-unit
        # shape is refused for its memory; the panel's --voxel-size makes it small.
        case = settings(voxel_size=0.5) if suffix in ff.io.VOXEL_SUFFIXES else settings()
        r = post(client, "/api/export", {"settings": case, "format": suffix})
        assert r.status_code == 200, (suffix, r.text)
        name = re.search(r'filename="?([^";]+)', r.headers["content-disposition"]).group(1)
        assert len(r.content) > 100, suffix
        if suffix == ".xml" or suffix in ff.io.VOXEL_SUFFIXES:  # with a side file: zipped
            assert name.endswith(".zip")
            names = zipfile.ZipFile(io.BytesIO(r.content)).namelist()
            assert any(n.endswith(suffix) for n in names) and len(names) == 2
        else:
            assert name.endswith(suffix)
    leftovers = [p for p in studio.folder.iterdir() if not p.name.startswith("upload-")]
    assert leftovers == []
    r = post(client, "/api/export", {"settings": settings(), "format": "../../x.npz"})
    assert r.status_code == 400 and "known formats" in r.json()["error"]


def test_tubes_option_reaches_the_writer(client):
    plain = post(client, "/api/export", {"settings": settings(), "format": ".obj"}).content
    tubes = post(client, "/api/export", {"settings": settings(tubes=True), "format": ".obj"})
    assert b"\nf " in tubes.content and b"\nf " not in plain


def test_a_tube_mesh_over_the_memory_is_refused_before_the_fill(client, monkeypatch):
    monkeypatch.setattr(ff._util, "available_memory", lambda: 1 << 30)
    case = settings(count=200000, tubes=True, tube_sides=64)
    r = post(client, "/api/export", {"settings": case, "format": ".obj"})
    assert r.status_code == 400 and "tube sides" in r.json()["error"], r.text
    assert "200000 fibers" in r.json()["error"]


def test_ghost_of_a_builtin_shape_is_a_closed_surface(client):
    r = client.get("/api/ghost?shape=builtin:sphere", headers=ORIGIN)
    nv, nf = np.frombuffer(r.content[:8], np.uint32)
    v = np.frombuffer(r.content, np.float32, 3 * nv, 8).reshape(-1, 3)
    radius = np.linalg.norm(v - v.mean(axis=0), axis=1)
    assert nf > 1000 and np.allclose(radius, radius.mean(), rtol=0.03)


# ---- superseding and many clients ------------------------------------------------------


def test_a_newer_change_supersedes_the_running_fill(client):
    with client.websocket_connect("/ws", headers=ORIGIN) as ws:
        ws.send_text(json.dumps({"type": "fill", "id": 1, "settings": settings(count=20000)}))
        ws.send_text(json.dumps({"type": "fill", "id": 2, "settings": settings(count=64)}))
        header = receive(ws)
    assert header["type"] == "geometry" and header["id"] == 2 and header["fibers"] == 64


def test_a_newer_change_stops_a_long_contact_pass_within_a_second(client):
    """Superseded in the middle of a no-overlap fill: the kernels look at the page's newest
    change between their chunks of work (``fiberfill.stop_when``), so the newer fill's
    fibers come within a second, not when the contact pass ends."""
    import time

    long = settings(count=3000, no_overlap=True, radius="0.3")  # about 16 s in all
    with client.websocket_connect("/ws", headers=ORIGIN) as ws:
        ws.send_text(json.dumps({"type": "fill", "id": 1, "settings": long}))
        while True:  # wait until the contact pass runs
            out = json.loads(ws.receive()["text"])
            assert out["type"] == "progress", out
            if out["stage"] == "contact" and out["fraction"] > 0:
                break
        t = time.perf_counter()
        ws.send_text(json.dumps({"type": "fill", "id": 2, "settings": settings(count=64)}))
        header = receive(ws)
        waited = time.perf_counter() - t
    assert header["type"] == "geometry" and header["id"] == 2
    assert waited < 1.0, waited


def test_the_fibers_come_first_then_the_measures(client):
    """One binary message with the fibers, then the measures: they never delay the redraw."""

    def messages(ws, until_id):
        seen = []
        while not seen or seen[-1] != ("measures", until_id):
            msg = ws.receive()
            if msg.get("bytes"):
                data = msg["bytes"]
                head = json.loads(data[4 : 4 + int.from_bytes(data[:4], "little")])
                seen.append(("geometry", head["id"]))
            elif (out := json.loads(msg["text"]))["type"] != "progress":
                seen.append((out["type"], out["id"]))
        return seen

    with client.websocket_connect("/ws", headers=ORIGIN) as ws:
        ws.send_text(json.dumps({"type": "fill", "id": 5, "settings": settings(count=64)}))
        assert messages(ws, 5) == [("geometry", 5), ("measures", 5)]
        ws.send_text(json.dumps({"type": "fill", "id": 6, "settings": settings(seed=8)}))
        assert messages(ws, 6) == [("geometry", 6), ("measures", 6)]


def test_a_page_that_acks_gets_the_depth_and_measures_after_its_frame(client, studio):
    """``depth: false, ack: true`` (the page's fill): the fibers come quantised and without
    depth; nothing more until the page says it drew them, then the depth (the grid's, to
    the float32 bit) and the measures with the server's times."""
    from fiberfill.viewer.wire import geometry_message

    def binary_header(data):
        return json.loads(data[4 : 4 + int.from_bytes(data[:4], "little")])

    with client.websocket_connect("/ws", headers=ORIGIN) as ws:
        fill = {"type": "fill", "id": 9, "settings": settings(seed=9), "depth": False, "ack": True}
        ws.send_text(json.dumps(fill))
        msg = ws.receive()
        while not msg.get("bytes"):  # progress only
            assert json.loads(msg["text"])["type"] == "progress"
            msg = ws.receive()
        geometry = msg["bytes"]
        head = binary_header(geometry)
        assert (head["type"], head["id"], head["depth"]) == ("geometry", 9, False)
        assert "quantised" in head
        req = studio.request(settings(seed=9))
        agg, shape, grid, _ = studio.aggregate(req)
        assert len(geometry) == len(geometry_message(agg, None, shape.bounds, quantised=True,
                                                     **{k: head[k] for k in
                                                        ("id", "command", "recipe_file",
                                                         "timings")}))  # fmt: skip
        time.sleep(0.3)
        ws.send_text(json.dumps({"type": "drawn", "id": 9}))
        depth = ws.receive()["bytes"]
        dhead = binary_header(depth)
        assert (dhead["type"], dhead["id"], dhead["vertices"]) == ("depth", 9, len(agg.points))
        at = 4 + int.from_bytes(depth[:4], "little")
        got = np.frombuffer(depth, np.float32, len(agg.points), at)
        assert np.array_equal(got, grid.sample(agg.points).astype(np.float32))
        out = json.loads(ws.receive()["text"])
        assert (out["type"], out["id"]) == ("measures", 9)
        server = out["server"]
        assert set(server) == {"queued", "fill", "message", "sent"}
        assert 0 <= server["queued"] + server["fill"] + server["message"] <= server["sent"]


@pytest.mark.parametrize("n", [0, 1, 2, 5, 1000])
def test_quantised_points_are_the_plain_numpy_rounding(n):
    """``wire._quantised`` (column by column, for speed) gives the steps of the one-line
    numpy formula, bit for bit, padded to a whole float32."""
    from fiberfill.viewer.wire import _quantised

    points = np.random.default_rng(n).normal(size=(n, 3)) * [30, 1, 1e-3] + [0, 5, -7]
    got, lo, hi = _quantised(points)
    assert got.dtype == np.float32 and got.size == (3 * n + 1) // 2
    if n:
        assert np.array_equal(lo, points.min(axis=0)) and np.array_equal(hi, points.max(axis=0))
        want = np.rint((points - lo) * (65535.0 / np.maximum(hi - lo, 1e-30))).astype(np.uint16)
        assert np.array_equal(got.view(np.uint16)[: 3 * n], want.ravel())


def test_a_page_that_never_says_drawn_still_gets_its_measures(client, monkeypatch):
    """A hidden page draws no frames: the measures wait for its "drawn" a while only."""
    from fiberfill.studio import page

    monkeypatch.setattr(page, "DRAWN_WAIT_SECONDS", 0.2)
    with client.websocket_connect("/ws", headers=ORIGIN) as ws:
        fill = {"type": "fill", "id": 3, "settings": settings(seed=3), "ack": True}
        ws.send_text(json.dumps(fill))
        seen = []
        while "measures" not in seen:
            msg = ws.receive()
            seen.append("binary" if msg.get("bytes") else json.loads(msg["text"])["type"])
    assert [t for t in seen if t != "progress"] == ["binary", "measures"]  # depth included


def _serve(tmp_path):
    env = os.environ | {"TMPDIR": str(tmp_path)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "fiberfill.cli", "studio", "builtin:sphere", "--port", "0",
         "--no-browser"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    line = proc.stdout.readline()
    m = re.fullmatch(r"studio at (http://127\.0\.0\.1:(\d+)/)\n", line)
    assert m, line + proc.stderr.read()
    return proc, m.group(1), int(m.group(2))


def _rss_mib(pid):
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def test_twenty_clients_changing_settings_at_once(tmp_path):
    websockets = pytest.importorskip("websockets")
    proc, url, port = _serve(tmp_path)
    try:

        async def one(i):
            async with websockets.connect(
                f"ws://127.0.0.1:{port}/ws", origin=f"http://127.0.0.1:{port}", max_size=None
            ) as ws:
                for k in range(5):
                    s = settings(count=64 + 16 * k + i, seed=i)
                    await ws.send(json.dumps({"type": "fill", "id": k, "settings": s}))
                while True:
                    msg = await asyncio.wait_for(ws.recv(), 120)
                    if isinstance(msg, bytes):
                        header = json.loads(msg[4 : 4 + int.from_bytes(msg[:4], "little")])
                        if header["id"] == 4:
                            return header["fibers"] == 64 + 64 + i
                        assert header["id"] < 4
                    elif json.loads(msg)["type"] == "error":
                        return "refused"

        async def all_clients():
            return await asyncio.gather(*(one(i) for i in range(20)))

        t0 = time.perf_counter()
        results = asyncio.run(all_clients())
        assert all(r is True for r in results), results
        assert time.perf_counter() - t0 < 120
        assert proc.poll() is None  # still up
        assert _rss_mib(proc.pid) < 1500
        import httpx

        assert httpx.get(url + "api/schema").status_code == 200
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert not list(tmp_path.glob("fiberfill-studio-*"))  # its private folder is gone


def test_other_host_prints_a_warning(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "fiberfill.cli", "studio", "--host", "0.0.0.0", "--port", "0",
         "--no-browser"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        line = proc.stdout.readline()
        assert line.startswith("studio at http://0.0.0.0:")
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    assert err.startswith("warning: --host 0.0.0.0 lets other machines reach the studio")
