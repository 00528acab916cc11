"""fiberfill studio: change-to-frame latency in a real browser, and the server's memory.

Latency is measured in the page (``studio.js``): from the input event's timestamp to the
animation frame after the one that drew the new fibers, for a change of the seed (a full
refill on the cached grid: new fibers, new placement, new fit). Headless Debian chromium
draws with software WebGL (SwiftShader), so the figures include a CPU rasteriser.
Memory: the studio process's resident set before and after 200 changes of the count and
seed over one websocket, each waited for.
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import table, write_section  # noqa: E402

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]  # fmt: skip
SIZES = [(2048, 15), (20_000, 5), (100_000, 3)]


def serve():
    proc = subprocess.Popen(
        [sys.executable, "-m", "fiberfill.cli", "studio", "--port", "0", "--no-browser"],
        stdout=subprocess.PIPE,
        text=True,
    )
    m = re.fullmatch(r"studio at (http://127\.0\.0\.1:(\d+)/)\n", proc.stdout.readline())
    return proc, m.group(1), int(m.group(2))


def rss_mib(pid):
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def latencies(url):
    from playwright.sync_api import sync_playwright

    rows = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        for count, repeats in SIZES:
            page.goto(f"{url}?count={count}&seed=1")
            page.wait_for_function(
                f"window.studio.drawn && window.studio.drawn.fibers === {count}", timeout=300_000
            )
            page.wait_for_timeout(500)
            ms, fill, parts = [], [], []
            for k in range(repeats):
                before = page.evaluate("window.studio.latencies.length")
                page.fill("#opt-seed", str(100 + k))
                page.wait_for_function(
                    f"window.studio.drawn.seed === {100 + k} && "
                    f"window.studio.latencies.length > {before}",
                    timeout=300_000,
                )
                last = page.evaluate("window.studio.latencies.at(-1)")
                ms.append(last["ms"])
                parts.append([last[k] for k in ("answer", "build", "draw")])
                # Let the measures of this fill finish so they do not compete with the next.
                page.wait_for_function(
                    f"window.studio.measuresId === {last['id']}", timeout=300_000
                )
                fill.append(1000 * page.evaluate("window.studio.measures.fill_seconds"))
                page.wait_for_timeout(300)
            answer, build, draw = (statistics.median(p) for p in zip(*parts, strict=True))
            rows.append([count, repeats, statistics.median(ms), min(ms), statistics.median(fill),
                         answer, build, draw])  # fmt: skip
        browser.close()
    return rows


def memory(port, pid, changes=200):
    import websockets

    async def run(n):
        async with websockets.connect(
            f"ws://127.0.0.1:{port}/ws", origin=f"http://127.0.0.1:{port}", max_size=None
        ) as ws:
            for i in range(n):
                args = {"count": 500 + 37 * (i % 50), "seed": i}
                await ws.send(json.dumps({"type": "fill", "id": i, "settings": {"args": args}}))
                while True:
                    msg = await ws.recv()
                    if not isinstance(msg, bytes) and json.loads(msg)["type"] == "measures":
                        break

    t0 = time.perf_counter()
    asyncio.run(run(20))
    early = rss_mib(pid)
    asyncio.run(run(changes - 20))
    return early, rss_mib(pid), time.perf_counter() - t0


def main():
    load = os.getloadavg()[0]
    proc, url, port = serve()
    try:
        rows = latencies(url)
        before, after, seconds = memory(port, proc.pid)
        small = rows[0]
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(30)
    body = (
        __doc__.split("\n\n", 1)[1]
        + "\n"
        + table(
            [
                "fibers",
                "changes",
                "change to frame (ms)",
                "best (ms)",
                "fill (ms)",
                "fibers arrive (ms)",
                "build (ms)",
                "draw to next frame (ms)",
            ],  # fmt: skip
            rows,
        )
        + f"\n\nLoad average at the start: {load:.1f} on 2 cores (the machine was shared). "
        "Medians. *fill*: the library's t1 + fit time; *fibers arrive*: input event to the "
        "binary message in the page (the server's whole fill, its grid sample and the "
        "send); *draw to next frame*: the draw call until the next animation frame. "
        f"For 2048 fibers the change is on screen {small[2]:.0f} ms after the input "
        f"({'within' if small[2] <= 100 else 'over'} the issue's 100 ms), of which the "
        f"fill itself is {small[4]:.0f} ms and the software draw {small[7]:.0f} ms.\n\n"
        f"Server memory, after the page's fills above: {before:.0f} MiB resident after 20 "
        f"changes over one websocket, {after:.0f} MiB after 200 ({seconds:.0f} s, 500 to "
        "2313 fibers each, measures included): the studio keeps the last four aggregates "
        "and four grids, so it does not grow with the number of changes.\n"
    )
    write_section(
        "studio", "Studio: change to frame in the browser (issue 16)", body,
        "python benchmarks/bench_studio.py",
    )  # fmt: skip


if __name__ == "__main__":
    main()
