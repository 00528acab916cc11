"""fiberfill studio in a real browser: Playwright driving Debian's chromium."""

import io
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
if not CHROMIUM.exists():
    pytest.skip(
        "Debian's chromium is absent (apt-get install chromium; .ci/run installs it)",
        allow_module_level=True,
    )
pytest.importorskip("playwright", reason="the playwright package is not installed")
pytest.importorskip("starlette", reason="the studio extra (starlette) is not installed")
from playwright.sync_api import sync_playwright  # noqa: E402

import fiberfill as ff  # noqa: E402

ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


@pytest.fixture(scope="module")
def server():
    proc = subprocess.Popen(
        [sys.executable, "-m", "fiberfill.cli", "studio", "--port", "0", "--no-browser"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    line = proc.stdout.readline()
    m = re.fullmatch(r"studio at (http://127\.0\.0\.1:\d+/)\n", line)
    assert m, line + proc.stderr.read()
    yield m.group(1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser, server):
    context = browser.new_context(viewport={"width": 1200, "height": 760}, accept_downloads=True)
    pg = context.new_page()
    errors = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(server + "?count=2048&seed=11")
    drawn(pg, lambda d: d["fibers"] == 2048)
    yield pg
    context.close()
    assert errors == []


def drawn(pg, ok, timeout=90_000):
    """Wait until the drawn fill (window.studio.drawn) satisfies ``ok``; return it."""
    pg.wait_for_function("window.studio && window.studio.drawn !== null", timeout=timeout)
    pg.wait_for_timeout(50)
    for _ in range(timeout // 100):
        d = pg.evaluate("window.studio.drawn")
        if d and ok(d):
            return d
        pg.wait_for_timeout(100)
    raise AssertionError(f"never drawn as expected; last {d}")


def measures(pg, ok, timeout=90_000):
    for _ in range(timeout // 100):
        m = pg.evaluate("window.studio.measures")
        if m and ok(m):
            return m
        pg.wait_for_timeout(100)
    raise AssertionError(f"measures never came as expected; last {m}")


def canvas_pixels(pg) -> np.ndarray:
    from PIL import Image

    png = pg.locator("#canvas").screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), np.int16)


def test_canvas_shows_fibers_and_ghost(page):
    page.wait_for_function("window.studio.ghost && window.studio.ghost.triangles > 1000")
    page.wait_for_timeout(200)
    img = canvas_pixels(page)
    dark = (img.sum(axis=2) < 450).mean()  # fiber pixels (grey-brown), not white or ghost
    assert 0.02 < dark < 0.6, dark
    page.get_by_label("ghost", exact=True).uncheck()
    page.wait_for_timeout(300)
    no_ghost = canvas_pixels(page)

    def tinted(a):  # light blue-grey pixels: the ghost over the white background
        return (((a[..., 2] - a[..., 0]) >= 4) & (a.sum(axis=2) > 600)).mean()

    assert tinted(img) > tinted(no_ghost) + 0.02


def test_changing_count_and_crimp_redraws_and_remeasures(page):
    first = page.evaluate("window.studio.drawn")
    m0 = measures(page, lambda m: m["fibers"] == 2048)
    before = canvas_pixels(page)
    page.get_by_label("-n/--count").fill("400")
    d = drawn(page, lambda d: d["fibers"] == 400)
    assert d["checksum"] != first["checksum"] and "--count 400" in d["command"]
    m1 = measures(page, lambda m: m["fibers"] == 400)
    assert m1["volume_fraction"] < m0["volume_fraction"] / 4
    after = canvas_pixels(page)
    assert (before.sum(axis=2) < 450).mean() > 2 * (after.sum(axis=2) < 450).mean()
    page.get_by_label("--crimp").select_option("t1a")  # straight fibers
    d2 = drawn(page, lambda x: "--crimp t1a" in x["command"])
    assert d2["fibers"] == 400 and d2["checksum"] != d["checksum"]
    m2 = measures(page, lambda m: m["fibers"] == 400 and m != m1)
    assert m2["uniformity_cv"] != m1["uniformity_cv"]
    assert re.search(r"400 fibers drawn \d+ ms after the change", page.inner_text("#latency"))


def test_a_new_fill_redraws_only_the_fibers_layer(page):
    """With software WebGL the page draws thin fibers itself; a new seed leaves WebGL
    (the ghost) alone and reuses the raster's buffers."""
    assert page.evaluate("window.studio.thin") == "cpu"  # headless chromium: SwiftShader
    page.wait_for_function("window.studio.ghost !== null")
    page.wait_for_timeout(300)
    before = page.evaluate("[window.studio.draws, window.studio.allocations]")
    page.get_by_label("--seed").fill("12")
    drawn(page, lambda d: d["seed"] == 12)
    draws, allocations = page.evaluate("[window.studio.draws, window.studio.allocations]")
    assert draws["flat"] == before[0]["flat"] + 1 and draws["gl"] == before[0]["gl"]
    assert allocations == before[1]
    assert page.evaluate("window.studio.latencies.at(-1).mode") == "cpu"


def test_webgl_lines_and_the_pages_own_lines_agree(page, browser, server):
    """The same fill drawn by WebGL (as with a GPU) and by the page's rasteriser: the same
    pixels within one; WebGL's line buffers are updated in place for a new seed."""
    page.wait_for_function("window.studio.ghost !== null")
    page.wait_for_timeout(300)
    own = canvas_pixels(page).sum(axis=2) < 450
    context = browser.new_context(viewport={"width": 1200, "height": 760})
    context.add_init_script("window.studioDraw = 'webgl'")
    pg = context.new_page()
    pg.goto(page.url)
    drawn(pg, lambda d: d["fibers"] == 2048)
    pg.wait_for_function("window.studio.ghost !== null")
    pg.wait_for_timeout(300)
    assert pg.evaluate("window.studio.thin") == "webgl"
    gl = canvas_pixels(pg).sum(axis=2) < 450
    assert 0.8 < gl.mean() / own.mean() < 1.25, (gl.mean(), own.mean())

    def near(a, b):  # the fraction of a's pixels with one of b's within one pixel
        grown = b.copy()
        for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)):
            grown |= np.roll(np.roll(b, dy, 0), dx, 1)
        return (a & grown).sum() / a.sum()

    assert near(own, gl) > 0.9 and near(gl, own) > 0.9, (near(own, gl), near(gl, own))
    allocations = pg.evaluate("window.studio.allocations.lines")
    pg.get_by_label("--seed").fill("12")
    drawn(pg, lambda d: d["seed"] == 12)
    assert pg.evaluate("window.studio.allocations.lines") == allocations
    assert pg.evaluate("window.studio.latencies.at(-1).mode") == "webgl"
    context.close()


def test_export_obj_and_npz(page, tmp_path):
    d = page.evaluate("window.studio.drawn")
    for suffix in (".npz", ".obj"):
        page.get_by_label("format", exact=True).select_option(suffix)
        with page.expect_download() as dl:
            page.click("#export")
        path = tmp_path / dl.value.suggested_filename
        dl.value.save_as(path)
        assert path.suffix == suffix
        if suffix == ".npz":
            agg = ff.read(path)
            assert agg.n_fibers == 2048 and agg.params["seed"] == 11
            assert len(agg.points) == d["vertices"]
        else:
            text = path.read_text()
            assert text.count("\nv ") == d["vertices"] and text.count("\nl ") == 2048


def test_load_a_recipe_file(page, tmp_path):
    recipe = tmp_path / "two.toml"
    recipe.write_text(
        'name = "two"\n\n[[kind]]\nname = "red"\nproportion = 3\ncrimp = "t2d"\n'
        'length = 8.0\ncolor = [0.8, 0.1, 0.1]\n\n[[kind]]\nname = "blue"\nproportion = 1\n'
        'crimp = "t1a"\nlength = [4.0, 12.0]\ncolor = [0.1, 0.1, 0.8]\n'
    )
    page.get_by_label("load recipe .toml").set_input_files(str(recipe))
    d = drawn(page, lambda x: "--recipe studio-mixture-" in x["command"])
    assert d["fibers"] == 2048
    assert page.locator("#mixture .kind").count() == 2
    assert page.locator('#mixture input[data-key="name"]').nth(1).input_value() == "blue"
    img = canvas_pixels(page)
    red = ((img[..., 0] - img[..., 2]) > 80).mean()
    assert red > 0.01, red
    # The editor: more of the blue kind is a new mixture, a new recipe file, bluer fibers.
    page.locator('#mixture input[data-key="proportion"]').nth(1).fill("9")
    d2 = drawn(page, lambda x: "--recipe studio-mixture-" in x["command"] and x != d)
    assert d2["command"] != d["command"] and d2["checksum"] != d["checksum"]
    img2 = canvas_pixels(page)
    assert ((img2[..., 0] - img2[..., 2]) > 80).mean() < red / 2


def test_reloading_the_shared_url_gives_the_same_aggregate(page, browser):
    page.get_by_label("-n/--count").fill("777")
    page.get_by_label("--length").fill("6 14")
    page.click("#new-seed")
    d = drawn(page, lambda x: x["fibers"] == 777 and "--length 6 14" in x["command"])
    url = page.url
    assert "count=777" in url
    other = browser.new_page()
    other.goto(url)
    d2 = drawn(other, lambda x: x["fibers"] == 777)
    assert (d2["seed"], d2["checksum"], d2["command"]) == (d["seed"], d["checksum"], d["command"])
    other.close()


def test_bad_value_shows_the_one_line_message(page):
    page.get_by_label("-n/--count").fill("12abc")
    page.wait_for_selector("#error:not([hidden])")
    text = page.inner_text("#error")
    assert text == "fiberfill: error: argument -n/--count: '12abc' is not a whole number"
    page.get_by_label("-n/--count").fill("300000")
    page.wait_for_function("document.getElementById('error').textContent.includes('at most')")
    page.get_by_label("-n/--count").fill("100")
    drawn(page, lambda x: x["fibers"] == 100)
    assert page.locator("#error").is_hidden()


def test_a_foreign_page_cannot_use_the_studio(browser, server):
    pg = browser.new_page()
    pg.route("http://evil.example/", lambda r: r.fulfill(body="<html>evil</html>",
                                                         content_type="text/html"))  # fmt: skip
    pg.goto("http://evil.example/")
    ws_url = server.replace("http", "ws") + "ws"
    outcome = pg.evaluate(
        """(url) => new Promise((done) => {
            const ws = new WebSocket(url);
            ws.onopen = () => done('open');
            ws.onerror = () => done('refused');
        })""",
        ws_url,
    )
    assert outcome == "refused"
    status = pg.evaluate(
        """(url) => fetch(url, {method: 'POST', body: '{}', mode: 'no-cors'})
            .then((r) => r.type, (e) => 'failed')""",
        server + "api/export",
    )
    assert status in ("opaque", "failed")  # no readable answer; the server said 403
    pg.close()


def test_render_button_shows_a_mitsuba_image(page):
    pytest.importorskip("mitsuba", reason="mitsuba is not installed")
    page.get_by_label("-n/--count").fill("300")
    drawn(page, lambda x: x["fibers"] == 300)
    page.get_by_label("samples").fill("4")
    page.get_by_role("button", name="render view").click()
    done = "document.getElementById('render-status').textContent"
    page.wait_for_function(f"{done}.startsWith('rendered') || {done}.includes('error')",
                           timeout=60_000)  # fmt: skip
    assert "rendered in" in page.inner_text("#render-status")
    size = page.evaluate("[document.getElementById('render-img').naturalWidth, "
                         "document.getElementById('render-img').naturalHeight]")  # fmt: skip
    assert size[0] == 640 and size[1] > 100
    # The image shows over the view, inside the window: where the person is looking.
    img, view = page.locator("#render-img").bounding_box(), page.locator("#view").bounding_box()
    assert view["x"] <= img["x"] and img["x"] + img["width"] <= view["x"] + view["width"] + 1
    assert view["y"] <= img["y"] and img["y"] + img["height"] <= 760
    page.get_by_role("button", name="close").click()
    assert page.locator("#render-view").is_hidden()


def test_colour_by_depth_and_misfit(page):
    page.get_by_label("colour by").select_option("depth")
    page.wait_for_timeout(300)
    img = canvas_pixels(page)
    green = ((img[..., 1] - img[..., 2] > 40) & (img[..., 1] > 120)).mean()  # the ramp's greens
    assert green > 0.01, green
    page.get_by_label("colour by").select_option(
        "misfit"
    )  # every fiber fits: all light grey, no red
    page.wait_for_timeout(300)
    img = canvas_pixels(page)
    assert ((img[..., 0] - img[..., 1]) > 80).mean() < 0.001


def test_colour_by_is_in_the_url_and_a_page_opened_from_it_starts_so(page, browser):
    """The view's colour goes in the URL; a page opened from it asks for the depth with
    its first fibers (``"depth": true``) and draws the ramp."""
    page.get_by_label("colour by").select_option("depth")
    page.wait_for_function("location.search.includes('colour=depth')")
    other = browser.new_page(viewport={"width": 1200, "height": 760})
    other.goto(page.url)
    drawn(other, lambda d: d["fibers"] == 2048)
    assert other.get_by_label("colour by").input_value() == "depth"
    other.wait_for_timeout(200)
    img = canvas_pixels(other)
    assert ((img[..., 1] - img[..., 2] > 40) & (img[..., 1] > 120)).mean() > 0.01
    other.close()


def test_upload_a_mesh_and_fill_it(page):
    from conftest import mesh_path

    mesh = mesh_path("stanford-bunny-closed-3k.off")
    page.get_by_label("--resolution").fill("64")
    drawn(page, lambda x: "--resolution 64" in x["command"])
    page.get_by_label("upload mesh").set_input_files(str(mesh))
    d = drawn(page, lambda x: x["command"].startswith(f"fiberfill fill {mesh.name}"))
    assert "--scale-to 50" in d["command"] and d["fibers"] == 2048
    page.wait_for_function("window.studio.ghost && window.studio.ghost.triangles === 6966")


def test_every_control_is_labelled_and_axe_finds_nothing_serious(page):
    """Every control has a label tied to it (for= or nesting, or an aria-label), and an
    axe-core scan of the page, with a recipe's kinds in the editor, reports no serious or
    critical violation."""
    axe = pytest.importorskip(
        "axe_playwright_python.sync_playwright", reason="no axe-playwright-python"
    )
    page.get_by_label("--recipe").select_option("house-dust")
    drawn(page, lambda d: "--recipe house-dust" in d["command"])
    unnamed = page.evaluate("""[...document.querySelectorAll('input, select, textarea')]
        .filter((e) => !e.labels.length && !e.getAttribute('aria-label')).map((e) => e.id)""")
    assert unnamed == []
    found = axe.Axe().run(page).response["violations"]
    bad = [(v["id"], [n["target"] for n in v["nodes"]]) for v in found
           if v["impact"] in ("serious", "critical")]  # fmt: skip
    assert bad == []


def test_labels_focus_their_controls_and_the_keyboard_reaches_every_one(page):
    page.click('label[for="opt-count"]')
    assert page.evaluate("document.activeElement.id") == "opt-count"
    reached = set()
    page.locator("#shape").focus()
    for _ in range(120):
        page.keyboard.press("Tab")
        reached.add(page.evaluate("document.activeElement.id || document.activeElement.tagName"))
    wanted = ["upload", "opt-count", "count-slider", "opt-seed", "new-seed", "opt-recipe"]
    wanted += ["load-recipe", "canvas", "ghost", "colour", "format", "render", "samples"]
    for control in wanted:
        assert control in reached, control
    # The focused view answers the keyboard: shift+arrow orbits, and the view redraws.
    page.locator("#canvas").focus()
    before = page.evaluate("window.studio.draws.flat")
    page.keyboard.press("Shift+ArrowLeft")
    page.wait_for_function(f"window.studio.draws.flat > {before}")


def test_the_count_slider_stops_where_a_person_aims_and_the_box_takes_any_count(page):
    slider = page.get_by_label("fiber count, in steps")
    box = slider.bounding_box()
    counts = []
    for at in (0.25, 0.5):
        page.mouse.click(box["x"] + at * box["width"], box["y"] + box["height"] / 2)
        counts.append(int(page.get_by_label("-n/--count").input_value()))
    assert 70 <= counts[0] <= 200 and 700 <= counts[1] <= 2000, counts
    drawn(page, lambda d: d["fibers"] == counts[1])
    slider.press("ArrowRight")  # one stop up: 1000 -> 1500, 1500 -> 2000
    up = int(page.get_by_label("-n/--count").input_value())
    assert counts[1] < up <= 2 * counts[1]
    page.get_by_label("-n/--count").fill("2047")
    drawn(page, lambda d: d["fibers"] == 2047)
    assert slider.get_attribute("aria-valuetext") == "2047 fibers"


def test_flex_is_a_toggle_and_a_slider_and_the_fill_bends(page):
    """The schema's ``slider`` field: --flex is off until toggled; on, the slider sets the
    stiffness on a log scale, the box beside it takes any value, and the fill relaxes."""
    toggle, slider = page.get_by_label("--flex on"), page.get_by_label("--flex, from 0.1")
    box = page.get_by_label("--flex STIFFNESS")
    assert not toggle.is_checked() and slider.is_disabled() and box.input_value() == ""
    page.get_by_label("-n/--count").fill("300")
    drawn(page, lambda d: d["fibers"] == 300)
    assert "flex_steps" not in page.evaluate("window.studio.measures || {}")
    toggle.check()
    assert box.input_value() == "1" and not slider.is_disabled()  # the middle of 0.1..10
    measures(page, lambda m: m.get("flex_steps", 0) > 0)
    assert "--flex 1" in drawn(page, lambda d: "--flex" in d["command"])["command"]
    slider.press("ArrowRight")  # one of 40 steps up: 10 ** 0.05
    assert box.input_value() == "1.1"
    box.fill("3")
    assert slider.get_attribute("aria-valuetext") == "--flex 3"
    drawn(page, lambda d: "--flex 3" in d["command"])
    toggle.uncheck()
    assert box.input_value() == "" and slider.is_disabled()
    drawn(page, lambda d: "--flex" not in d["command"])


def test_the_flex_allowance_is_a_toggle_and_a_slider_off_at_its_default(page):
    """--flex-allowance, a setting with a default, through the same ``slider`` field:
    off, it says the default it leaves in place; on, the slider's middle is 13 degrees
    (1 to 180 on a log scale) and the command carries it."""
    toggle = page.get_by_label("--flex-allowance on")
    slider = page.get_by_label("--flex-allowance, from 1 to 180")
    box = page.get_by_label("--flex-allowance DEG")
    assert not toggle.is_checked() and slider.is_disabled() and box.input_value() == ""
    assert slider.get_attribute("aria-valuetext") == "off: the default, 45 degrees"
    page.get_by_label("-n/--count").fill("300")
    page.get_by_label("--flex on").check()
    toggle.check()
    assert box.input_value() == "13" and not slider.is_disabled()
    assert (
        "--flex-allowance 13"
        in drawn(page, lambda d: "--flex-allowance" in d["command"])["command"]
    )
    measures(page, lambda m: m.get("flex_steps", 0) > 0)
    toggle.uncheck()
    drawn(page, lambda d: "--flex-allowance" not in d["command"])


def test_a_headless_screenshot_with_wait_frame_shows_the_fibers(server, tmp_path):
    """docs/studio.md's recipe: ``?wait=frame`` holds the load event until the first fibers
    are drawn, so chromium's own --screenshot captures them."""
    from PIL import Image

    png = tmp_path / "shot.png"
    subprocess.run([str(CHROMIUM), *ARGS, "--hide-scrollbars", "--window-size=1200,760",
                    f"--screenshot={png}", server + "?wait=frame&count=2048&seed=3"],
                   capture_output=True, timeout=120, check=True)  # fmt: skip
    img = np.asarray(Image.open(png).convert("RGB"), np.int16)
    assert img.shape == (760, 1200, 3)
    view = img[80:700, 330:900]  # the view, between the panel and the measures
    assert (view.sum(axis=2) < 450).mean() > 0.02
