"""``make bench``: run every ``bench_*.py`` and join their sections into BENCHMARKS.md.

Usage: ``python benchmarks/run_all.py [NAME ...]`` (names without ``bench_``; default all;
``--join`` runs nothing and only rejoins the sections). A section whose script is not run
keeps its last result file.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ORDER = (
    "fit core core_targets warm_fill outline command paper baselines scaling fit_params sdf io "
    "render contact packing flex settle flex_speed batch looks denoise alembic materials "
    "orientation elastica porespy studio studio27 notebook"
).split()

INTRO = """# fiberfill benchmarks

Every figure here is written by a script in `benchmarks/` (`make bench` runs them all and
rewrites this file; `python benchmarks/run_all.py NAME` reruns one section). Times are
medians of repeated runs on the machine named in each section; ratios compare runs made
in the same process. The shapes of the paper's figures are scaled so that the largest side
of the bounding box is 50 units (an assumption of SPEC §6: the paper gives no size).
"""


def main(argv):
    names = argv or [p.stem[len("bench_") :] for p in sorted(HERE.glob("bench_*.py"))]
    if names == ["--join"]:
        names = []
    for name in names:
        script = HERE / f"bench_{name}.py"
        if not script.is_file():
            known = sorted(p.stem for p in HERE.glob("bench_*.py"))
            sys.exit(f"no benchmark {script.name}; known: {', '.join(known)}")
        print(f"== {script.name}", flush=True)
        subprocess.run([sys.executable, str(script)], check=True)
    results = HERE / "results"
    found = {p.stem: p for p in results.glob("*.md")}
    ordered = [n for n in ORDER if n in found] + sorted(set(found) - set(ORDER))
    text = INTRO + "\n" + "\n".join(found[n].read_text() for n in ordered)
    (HERE.parent / "BENCHMARKS.md").write_text(text)
    print(f"wrote BENCHMARKS.md ({len(ordered)} sections)")


if __name__ == "__main__":
    main(sys.argv[1:])
