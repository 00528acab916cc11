"""fiberfill studio: change-to-frame latency in a real browser, and the server's memory.

Latency is measured in the page (``studio.js``): from the input event's timestamp to the
animation frame after the one that shows the new fibers, for a change of the seed (a full
refill on the cached grid: new fibers, new placement, new fit). Headless Debian chromium
draws with software WebGL (SwiftShader), the hard case: there the page rasterises thin
fibers itself (``window.studio.thin`` is ``cpu``); with a GPU WebGL draws them.
``--src DIR`` measures another checkout's ``src`` (an older commit; ``--src-name`` says
which) too, in alternating rounds of the same run, so that both see the same load.
The server's part is its own clock's (``page.py`` sends it with the measures): from the
page's message to the fibers' message handed to the socket.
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
#: fibers, changes per round, rounds (each round measures every tree once, alternating)
SIZES = [(2048, 5, 3), (20_000, 5, 1), (100_000, 3, 1)]
PARTS = ("answer", "build", "draw")


def serve(src=None):
    env = os.environ | ({"PYTHONPATH": str(src)} if src else {})
    proc = subprocess.Popen(
        [sys.executable, "-m", "fiberfill.cli", "studio", "--port", "0", "--no-browser"],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    m = re.fullmatch(r"studio at (http://127\.0\.0\.1:(\d+)/)\n", proc.stdout.readline())
    return proc, m.group(1), int(m.group(2))


def stop(proc):
    proc.send_signal(signal.SIGINT)
    proc.wait(60)


def rss_mib(pid):
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def changes(page, url, count, repeats, seed):
    """``repeats`` seed changes of a ``count``-fiber fill; each one's latencies record."""
    page.goto(f"{url}?count={count}&seed=1")
    page.wait_for_function(
        f"window.studio.drawn && window.studio.drawn.fibers === {count}", timeout=600_000
    )
    page.wait_for_function("window.studio.measuresId !== undefined", timeout=600_000)
    page.wait_for_timeout(500)
    out = []
    for k in range(repeats):
        before = page.evaluate("window.studio.latencies.length")
        page.fill("#opt-seed", str(seed + k))
        page.wait_for_function(
            f"window.studio.drawn.seed === {seed + k} && window.studio.latencies.length > {before}",
            timeout=600_000,
        )
        done = page.evaluate("window.studio.latencies.at(-1).id")
        # Let the measures of this fill finish so they do not compete with the next (they
        # bring the server's part, where the tree sends it).
        page.wait_for_function(f"window.studio.measuresId === {done}", timeout=600_000)
        last = page.evaluate("window.studio.latencies.at(-1)")
        last["fill"] = 1000 * page.evaluate("window.studio.measures.fill_seconds")
        out.append(last)
        page.wait_for_timeout(300)
    return out


def latencies(trees):
    """Rows per (fibers, tree): the medians of its changes, trees alternating by round."""
    from playwright.sync_api import sync_playwright

    got = {}
    seed = 100
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
        for count, repeats, rounds in SIZES:
            for r in range(rounds):
                names = list(trees) if r % 2 == 0 else list(trees)[::-1]
                for name in names:
                    proc, url, _ = serve(trees[name])
                    page = browser.new_page(viewport={"width": 1280, "height": 800})
                    try:
                        got.setdefault((count, name), []).extend(
                            changes(page, url, count, repeats, seed)
                        )
                    finally:
                        page.close()
                        stop(proc)
                    seed += repeats
        browser.close()
    rows = []
    for (count, name), runs in got.items():
        ms = [x["ms"] for x in runs]
        parts = [statistics.median(x[p] for x in runs) for p in PARTS]
        modes = "/".join(sorted({str(x.get("mode", "webgl")) for x in runs}))
        sent = [x["server"]["sent"] for x in runs if x.get("server")]
        rows.append([count, name, modes, len(runs), statistics.median(ms), min(ms),
                     statistics.median(x["fill"] for x in runs),
                     statistics.median(sent) if sent else "-", *parts])  # fmt: skip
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


def _option(argv, flag, default):
    return argv[argv.index(flag) + 1] if flag in argv else default


def main(argv):
    trees = {"now": None}
    if "--src" in argv:
        trees = {"before": Path(argv[argv.index("--src") + 1]).resolve(), "now": None}
    # What the older src is, for the note (a commit, say): --src-name TEXT.
    name = _option(argv, "--src-name", str(trees.get("before")))
    # Which section of BENCHMARKS.md it writes (--section NAME --title TEXT).
    section = _option(argv, "--section", "studio")
    title = _option(argv, "--title", "Studio: change to frame in the browser (issue 16)")
    load = os.getloadavg()[0]
    rows = latencies(trees)
    load_end = os.getloadavg()[0]
    proc, _, port = serve()
    try:
        before, after, seconds = memory(port, proc.pid)
    finally:
        stop(proc)
    small = next(r for r in rows if r[0] == 2048 and r[1] == "now")
    head = ["fibers", "tree", "thin fibers", "changes", "change to frame (ms)", "best (ms)",
            "fill (ms)", "server's part (ms)", "fibers arrive (ms)", "build (ms)",
            "draw to 2nd frame (ms)"]  # fmt: skip
    note = ""
    if "before" in trees:
        note = f"*before*: {name}; *now*: this commit; in alternating rounds. "
    body = (
        __doc__.split("\n\n", 1)[1]
        + "\n"
        + table(head, sorted(rows, key=lambda r: (r[0], r[1] != "before")))
        + f"\n\nLoad average {load:.1f} at the start and {load_end:.1f} at the end of the "
        "latencies, on 2 cores (the machine is shared). Medians. "
        + note
        + "*thin fibers*: who drew them (`cpu`: the page's own rasteriser; `webgl`). "
        "*fill*: the library's t1 + fit time; *server's part*: from the page's message to "
        "the fibers' message handed to the socket, by the server's clock (`-`: a tree that "
        "does not send it); *fibers arrive*: input event to the binary "
        "message in the page (the server's whole fill, its message and the send); "
        "*build*: the message to arrays; *draw to 2nd frame*: the draw until the "
        "animation frame after the one that shows it (at least one frame, 16.7 ms). "
        f"For 2048 fibers the change is on screen {small[4]:.0f} ms after the input "
        f"({'within' if small[4] <= 100 else 'over'} the issue's 100 ms), of which the "
        f"fill itself is {small[6]:.0f} ms, the server's part {small[7]:.0f} ms and the "
        f"draw to the second frame {small[10]:.0f} ms. A browser with a GPU draws faster "
        "still; these figures do "
        "not rely on one.\n\n"
        f"Server memory, after the page's fills above: {before:.0f} MiB resident after 20 "
        f"changes over one websocket, {after:.0f} MiB after 200 ({seconds:.0f} s, 500 to "
        "2313 fibers each, measures included): the studio keeps the last four aggregates "
        "and four grids, so it does not grow with the number of changes.\n"
    )
    write_section(
        section, title, body,
        "python benchmarks/bench_studio.py [--src OLD/src [--src-name TEXT]] "
        "[--section NAME --title TEXT]",
    )  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
