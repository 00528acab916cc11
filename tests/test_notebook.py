"""``fiberfill.view`` in a notebook: the studio's viewer as an anywidget.

One end-to-end test in real JupyterLab (started on loopback here, driven by Playwright in
Debian's chromium): a cell fills and views, and the canvas draws the fibers. The others
check the widget's comm without a browser: what it sends, and only its own aggregate.
"""

import io
import json
import os
import secrets
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("anywidget", reason="the notebook extra (anywidget) is not installed")
import fiberfill as ff  # noqa: E402

CHROMIUM = Path("/usr/bin/chromium")


def _sent(viewer, message):
    """What ``viewer`` sends back for the page's ``message``: [(content, buffers)]."""
    out = []
    viewer.send = lambda content, buffers=None: out.append((content, buffers or []))
    viewer._answer(viewer, message, [])
    return out


@pytest.fixture(scope="module")
def two():
    a = ff.fill(ff.builtin("sphere"), 50, rng=1, resolution=32, measures="none")
    b = ff.fill(ff.builtin("box"), 70, rng=2, resolution=32, measures="none")
    return a, b


def test_the_widget_sends_the_studios_messages(two):
    agg, _ = two
    v = ff.view(agg, colour="depth")
    (modules, geometry, ghost) = _sent(v, {"type": "ready", "modules": True})
    assert set(modules[0]["modules"]) == {"three", "orbit", "viewer"}
    assert "export function createViewer" in modules[0]["modules"]["viewer"]
    data = bytes(geometry[1][0])
    head = json.loads(data[4 : 4 + int.from_bytes(data[:4], "little")])
    assert (head["fibers"], head["vertices"], head["depth"]) == (50, len(agg.points), False)
    # Points as uint16 steps across their box (half the bytes over the comm), to 1/65535.
    at, V = 4 + int.from_bytes(data[:4], "little"), len(agg.points)
    assert len(data) == at + 2 * 3 * V + 4 * 150  # 3V is even here: no padding
    lo, hi = (np.array(b) for b in head["quantised"])
    q = np.frombuffer(data[at : at + 6 * V], np.uint16).reshape(V, 3)
    assert np.abs(lo + q * (hi - lo) / 65535 - agg.points).max() <= (hi - lo).max() / 65535
    nv, nf = np.frombuffer(bytes(ghost[1][0])[:8], np.uint32)
    assert ghost[0]["type"] == "ghost" and nf > 500  # marching cubes of the sphere
    # A second widget on the page has viewer.js already: no modules again.
    again = _sent(ff.view(agg), {"type": "ready", "modules": False})
    assert [c["type"] for c, _ in again] == ["geometry", "ghost"]
    ((depth, (buf,)),) = _sent(v, {"type": "depth"})
    d = np.frombuffer(bytes(buf), np.float32)
    assert np.allclose(d, ff.builtin("sphere").sdf(agg.points), atol=1e-4) and d.max() < 0.5


def test_a_widget_answers_only_with_its_own_aggregate(two):
    """Nothing the page sends reaches another widget's aggregate: requests name no widget,
    file or path, and any key naming one is ignored."""
    a, b = two
    va, vb = ff.view(a), ff.view(b)
    for message in ({"type": "ready", "modules": False, "model_id": vb.model_id},
                    {"type": "depth", "widget": vb.model_id, "path": "/etc/passwd"}):  # fmt: skip
        for content, buffers in _sent(va, message):
            assert "box" not in json.dumps(content)
            if content["type"] == "geometry":
                head = bytes(buffers[0])
                assert json.loads(head[4 : 4 + int.from_bytes(head[:4], "little")])["fibers"] == 50
            if content["type"] == "depth":
                assert len(bytes(buffers[0])) == 4 * len(a.points) != 4 * len(b.points)
    assert _sent(va, {"type": "aggregate", "of": vb.model_id}) == []
    assert _sent(va, ["not", "an", "object"]) == []


def test_bad_arguments_are_one_line(two):
    with pytest.raises(ff.FiberfillError, match="colour is 'red'; the viewer colours by"):
        ff.view(two[0], colour="red")
    with pytest.raises(ff.FiberfillError, match="view takes an Aggregate, not list"):
        ff.view([1, 2])


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_jupyterlab_shows_a_fill_in_the_viewer_and_the_canvas_draws_fibers(tmp_path):
    if not CHROMIUM.exists():
        pytest.skip("Debian's chromium is absent (apt-get install chromium; .ci/run installs it)")
    pytest.importorskip("jupyterlab", reason="the notebook extra (jupyterlab) is not installed")
    pytest.importorskip("playwright", reason="the playwright package is not installed")
    from PIL import Image
    from playwright.sync_api import sync_playwright

    # The aggregate as the cell's last line: its own display is the viewer (ff.view's).
    cell = "import fiberfill as ff\nagg = ff.fill(ff.builtin('blob'), 2048, rng=1)\nagg"
    nb = {"cells": [{"cell_type": "code", "id": "view", "source": cell, "metadata": {},
                     "outputs": [], "execution_count": None}],
          "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3",
                                      "language": "python"}},
          "nbformat": 4, "nbformat_minor": 5}  # fmt: skip
    (tmp_path / "view.ipynb").write_text(json.dumps(nb))
    token, port = secrets.token_hex(16), _free_port()
    home = {k: str(tmp_path / k.lower()) for k in ("JUPYTER_CONFIG_DIR", "JUPYTER_RUNTIME_DIR",
                                                     "IPYTHONDIR")}  # fmt: skip
    src = str(Path(ff.__file__).parents[1])  # the kernel imports this fiberfill
    env = (
        os.environ | home | {"PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    )
    log = (tmp_path / "lab.log").open("w")  # JupyterLab's log (a pipe could fill and stall it)
    lab = subprocess.Popen(
        [sys.executable, "-m", "jupyterlab", "--no-browser", "--ip=127.0.0.1", f"--port={port}",
         f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={tmp_path}",
         "--LabApp.news_url=", "--allow-root", f"--LabServerApp.workspaces_dir={tmp_path}/ws"],
        stdout=subprocess.DEVNULL, stderr=log, env=env, cwd=tmp_path,
    )  # fmt: skip
    try:
        base = f"http://127.0.0.1:{port}"
        for _ in range(120):
            try:
                urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=2)
                break
            except OSError:
                time.sleep(0.5)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=["--headless",
                                         "--no-sandbox", "--disable-gpu"])  # fmt: skip
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.goto(f"{base}/lab/tree/view.ipynb?token={token}")
            # The kernel connected and idle first: a cell run before may be lost.
            idle = "document.body.innerText.includes('(ipykernel) | Idle')"
            page.wait_for_function(idle, timeout=120_000)
            page.locator(".jp-Cell .cm-content").first.click(timeout=120_000)
            page.keyboard.press("Shift+Enter")
            view = page.locator("[data-fibers]")
            view.wait_for(timeout=180_000)
            assert view.get_attribute("data-fibers") == "2048"
            page.wait_for_timeout(500)
            png = page.locator(".ff-view").screenshot()
            # Colour by depth: the depth comes over the comm, the fibers turn to the ramp.
            page.locator(".ff-view select").select_option("depth")
            page.wait_for_timeout(3000)
            depth = page.locator(".ff-view").screenshot()
            # Orbit: a drag on the view turns it.
            box = page.locator(".ff-gl").bounding_box()
            page.mouse.move(box["x"] + 300, box["y"] + 200)
            page.mouse.down()
            page.mouse.move(box["x"] + 420, box["y"] + 230, steps=5)
            page.mouse.up()
            page.wait_for_timeout(500)
            turned = page.locator(".ff-view").screenshot()
            browser.close()
    finally:
        lab.terminate()
        lab.wait(timeout=30)
        log.close()
    (tmp_path / "view.png").write_bytes(png)  # kept by pytest's tmp_path, to look at
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), np.int16)
    below_bar = img[40:]
    dark = (below_bar.sum(axis=2) < 450).mean()  # fibers, where an empty view is all white
    assert 0.02 < dark < 0.7, dark
    rgb = lambda b: np.asarray(Image.open(io.BytesIO(b)).convert("RGB"), np.int16)[40:]  # noqa: E731
    d = rgb(depth)
    assert ((d[..., 1] - d[..., 2] > 40) & (d[..., 1] > 120)).mean() > 0.005  # the ramp's greens
    assert (np.abs(rgb(turned) - d).sum(axis=2) > 60).mean() > 0.01  # turned
