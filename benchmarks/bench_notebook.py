"""``fiberfill.view`` in JupyterLab: how long a view takes to open.

JupyterLab is started on loopback with its own config and runtime folders; Playwright
drives headless Debian chromium (software WebGL). A first cell reads the aggregates
(blob, filled here and saved as .npz); then each ``ff.view(agg)`` cell is run, and the
time is taken from the key press that runs it to the first frame that shows its fibers
(the widget's ``data-fibers``): the kernel builds the message, sends viewer.js and three.js
once per page and the fibers as one binary buffer over the comm, the page draws.
"""

from __future__ import annotations

import json
import os
import secrets
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import table, write_section  # noqa: E402

SIZES = (2048, 20_000, 100_000)
REPEATS = 3
if os.environ.get("QUICK"):  # QUICK=N: one view of N fibers
    SIZES, REPEATS = (int(os.environ["QUICK"]),), 1


def _lab(folder: Path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    token = secrets.token_hex(16)
    names = ("JUPYTER_CONFIG_DIR", "JUPYTER_RUNTIME_DIR", "IPYTHONDIR")
    env = os.environ | {k: str(folder / k.lower()) for k in names}
    import fiberfill  # the kernel imports this fiberfill (the folder is its working directory)

    src = str(Path(fiberfill.__file__).parents[1])
    env["PYTHONPATH"] = os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])
    log = (folder / "lab.log").open("w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "jupyterlab", "--no-browser", "--ip=127.0.0.1", f"--port={port}",
         f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={folder}", "--allow-root",
         "--LabApp.news_url=", f"--LabServerApp.workspaces_dir={folder}/ws"],
        stdout=subprocess.DEVNULL, stderr=log, env=env, cwd=folder,
    )  # fmt: skip
    base = f"http://127.0.0.1:{port}"
    for _ in range(240):
        try:
            urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=2)
            break
        except OSError:
            time.sleep(0.5)
    return proc, f"{base}/lab/tree/bench.ipynb?token={token}"


def main() -> None:
    from playwright.sync_api import sync_playwright

    import fiberfill as ff

    folder = Path(tempfile.mkdtemp(prefix="bench-notebook-"))
    for n in SIZES:
        ff.write(ff.fill(ff.builtin("blob"), n, rng=1, measures="none"), folder / f"{n}.npz")
    read = f"import fiberfill as ff\naggs = {{n: ff.read(f'{{n}}.npz') for n in {SIZES!r}}}"
    cells = [read + "\nprint('read', len(aggs))"]
    cells += [f"ff.view(aggs[{n}])" for n in SIZES for _ in range(REPEATS)]
    nb = {"cells": [{"cell_type": "code", "id": f"c{i}", "source": c, "metadata": {},
                     "outputs": [], "execution_count": None} for i, c in enumerate(cells)],
          "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3",
                                      "language": "python"}},
          "nbformat": 4, "nbformat_minor": 5}  # fmt: skip
    (folder / "bench.ipynb").write_text(json.dumps(nb))
    load = [os.getloadavg()[0]]
    proc, url = _lab(folder)
    times: dict[int, list[float]] = {n: [] for n in SIZES}
    page_ms: dict[int, list[float]] = {n: [] for n in SIZES}
    parts: dict[int, list[dict]] = {n: [] for n in SIZES}
    try:
        with sync_playwright() as pw:
            args = ["--headless", "--no-sandbox", "--disable-gpu"]
            browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=args)
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.goto(url)
            editors = page.locator(".jp-Cell .cm-content")
            # The kernel connected and idle first: a cell run before may be lost.
            idle = "document.body.innerText.includes('(ipykernel) | Idle')"
            page.wait_for_function(idle, timeout=120_000)
            editors.first.click(timeout=120_000)
            page.keyboard.press("Shift+Enter")
            page.get_by_text(f"read {len(SIZES)}").wait_for(timeout=120_000)
            for i, n in enumerate(c for c in SIZES for _ in range(REPEATS)):
                editors.nth(i + 1).click()
                t0, pressed = time.perf_counter(), page.evaluate("Date.now()")
                page.keyboard.press("Shift+Enter")
                view = page.locator(".jp-Cell").nth(i + 1).locator(f"[data-fibers='{n}']")
                try:
                    view.wait_for(timeout=120_000)
                except Exception:
                    page.screenshot(path=str(folder / "failed.png"))
                    print("screenshot", folder / "failed.png")
                    raise
                seen = time.perf_counter() - t0
                # The page's own clock: key press to the frame (Playwright sees the
                # attribute only when the page's main thread is free again, seconds
                # later for 100k fibers, while it draws the ghost that came next).
                times[n].append((float(view.get_attribute("data-frame-at")) - pressed) / 1000)
                page_ms[n].append(float(view.get_attribute("data-open-ms")))
                parts[n].append(json.loads(view.get_attribute("data-times")))
                parts[n][-1]["render"] = float(view.get_attribute("data-render-at")) - pressed
                parts[n][-1]["seen"] = 1000 * seen
            browser.close()
    finally:
        proc.terminate()
        proc.wait(30)
    load.append(os.getloadavg()[0])
    print(json.dumps(parts))
    rows = [[n, REPEATS, statistics.median(times[n]), min(times[n]),
             statistics.median(page_ms[n]) / 1000] for n in SIZES]  # fmt: skip
    body = table(["fibers", "views", "run to first frame (s)", "best (s)",
                  "widget shown to first frame (s)"], rows)  # fmt: skip
    body += (
        f"\n\nLoad average {load[0]:.1f} at the start and {load[1]:.1f} at the end, on this "
        "shared machine. Medians. *run to first frame*: from the key press that runs the "
        "`ff.view(agg)` cell to the frame that shows the fibers, by the page's clock (the "
        "kernel's message, the comm, the page's draw; the first view of the page also gets "
        "viewer.js and three.js); "
        "*widget shown to first frame*: from the widget's render call in the page.\n"
    )
    if os.environ.get("QUICK"):  # a look, not the section
        print(body)
        return
    write_section("notebook", "Notebook: `fiberfill.view` opening in JupyterLab (issue 27)", body,
                  "python benchmarks/bench_notebook.py")  # fmt: skip


if __name__ == "__main__":
    main()
