#!/usr/bin/env python
"""Reruns the core-choice measurements: the fit kernel in numba (fiberfill's
_kernels.fit_fibers), in Cython + OpenMP (fitproto, built by meson-python) and in C++17 +
nanobind (port-kernels' _core.fit_fibers), on the replayed arguments of a real 2048-fiber
bunny fill (data/fit_args.npz, written by capture.py).

    /work/main/.venv/bin/python measure.py [PART ...] [--impls numba,cython,nanobind]
                                           [--rounds N]

Environment: CORE_CHOICE_PY, CORE_CHOICE_MAIN, CORE_CHOICE_CYTHON_VENV,
CORE_CHOICE_NUMBA_SRC (impls.py) override the /work paths.

PART is any of: equal speed callgrind import gil build wheel summary (default: all). Results go
to results/<part>.json; a summary is printed. Needs: /work/main/.venv (numba, nanobind,
scikit-build-core), /work/proto/.venv (cython, meson-python, meson, ninja), valgrind, cmake,
ninja; the Cython wheel unzipped in site-cython/ and the nanobind tree built in nb-build/
(see REPORT.md).
"""

import argparse
import ctypes
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import zipfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
RESULTS = os.path.join(HERE, "results")
# The interpreter with numba and nanobind, the checkout whose _core is built and wheeled,
# the venv with cython and meson-python: set these where the paths differ.
PY = os.environ.get("CORE_CHOICE_PY", "/work/main/.venv/bin/python")
PROTO_VENV = os.environ.get("CORE_CHOICE_CYTHON_VENV", os.path.join(HERE, ".venv"))
MAIN = os.environ.get("CORE_CHOICE_MAIN", "/work/main")
NB_SRC = os.path.join(HERE, "nb-src")  # port-kernels' committed tree (git archive)
CALLS = 21
CPU_NAME = (
    next(
        (
            line.split(":", 1)[1].strip()
            for line in open("/proc/cpuinfo")
            if line.startswith("model name")
        ),
        "?",
    )
    + f", {os.cpu_count()} cores"
)


def uptime():
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def commits():
    """The trees measured: main's HEAD (its _core's build and wheel) and the port tree's
    commit (nb-src/COMMIT, the nanobind _core called by the speed measures)."""
    head = subprocess.run(
        ["git", "-C", MAIN, "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    port = (
        open(os.path.join(NB_SRC, "COMMIT")).read().strip()[:7] if os.path.isdir(NB_SRC) else None
    )
    return {"main": head, "nb_src": port}


def save(part, data):
    data = dict(data, commits=commits(), cpu=CPU_NAME)
    os.makedirs(RESULTS, exist_ok=True)
    with open(os.path.join(RESULTS, part + ".json"), "w") as f:
        json.dump(data, f, indent=1)


def child(args):
    """Run ``measure.py _child MODE IMPL`` in a fresh process of PY; its JSON result."""
    out = subprocess.run(
        [PY, os.path.abspath(__file__), "_child", *args],
        check=True,
        capture_output=True,
        text=True,
        cwd=HERE,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


# ---- in the child process ---------------------------------------------------------------


def child_speed(impl):
    import impls

    a = impls.load_args()
    run = impls.IMPLS[impl]()
    out = {}
    for threads in (1, 2):
        for _ in range(2):  # warm: kernel loaded, pool started, pages touched
            run(impls.fresh(a), threads)
        ts, cpu = [], []
        for _ in range(CALLS):
            b = impls.fresh(a)
            c = time.process_time()
            t = time.perf_counter()
            run(b, threads)
            ts.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
        out[str(threads)] = ts
        out["cpu" + str(threads)] = cpu  # CPU seconds of all the process's threads
    return out


def child_callgrind(impl):
    """Under valgrind --instr-atstart=no: one warm call, then one counted call."""
    import impls

    cg = ctypes.CDLL(os.path.join(HERE, "cg", "cgctl.so"))
    a = impls.load_args()
    run = impls.IMPLS[impl]()
    run(impls.fresh(a), 1)
    b = impls.fresh(a)
    cg.cg_start()
    run(b, 1)
    cg.cg_stop()
    return {}


def child_import(impl):
    """Seconds to import the module (numpy already imported) and to make a first tiny
    call (for numba: loading the cached kernel)."""
    import impls  # the tiny call's arguments, made before the clock starts
    import numpy as np  # noqa: F401  (common to all three: not counted)

    b = impls.tiny_args()
    t0 = time.perf_counter()
    if impl == "numba":
        import types

        pkg = types.ModuleType("fiberfill")  # the kernels module without the package's
        pkg.__path__ = [os.path.join(impls.BASE_SRC, "fiberfill")]  # __init__ (trimesh...)
        sys.modules["fiberfill"] = pkg
        os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(HERE, "numba-cache"))
        from fiberfill import _kernels

        t1 = time.perf_counter()
        _kernels.fit_fibers(*[b[k] for k in impls.NAMES])
    elif impl == "cython":
        sys.path.insert(0, os.path.join(HERE, "site-cython"))
        import fitproto

        t1 = time.perf_counter()
        fitproto.fit_fibers(*[b[k] for k in impls.NAMES])
    else:
        sys.path.insert(0, os.path.join(HERE, "nb-build"))
        import _core

        t1 = time.perf_counter()
        impls.nb_call(_core, b, 1)
    t2 = time.perf_counter()
    return {"import": t1 - t0, "first_call": t2 - t1}


def child_gil(impl):
    """A Python thread counts while the kernel runs on the main thread (one kernel thread),
    against the count it reaches idle in the same time."""
    import impls

    a = impls.tiled(impls.load_args(), 8)  # one call, 8 times the bunny's fit
    run = impls.IMPLS[impl]()
    run(impls.fresh(impls.load_args()), 1)
    b = impls.fresh(a)

    def count_while(fn):
        stop = False
        n = 0

        def counter():
            nonlocal n
            while not stop:
                n += 1

        th = threading.Thread(target=counter)
        th.start()
        t = time.perf_counter()
        fn()
        dt = time.perf_counter() - t
        stop = True
        th.join()
        return n, dt

    busy, dt = count_while(lambda: run(b, 1))
    idle, _ = count_while(lambda: time.sleep(dt))
    return {"busy": busy, "idle": idle, "seconds": dt, "ratio": busy / idle}


# ---- the parts --------------------------------------------------------------------------


def part_equal(impls_):
    out = subprocess.run(
        [PY, os.path.join(HERE, "check_equal.py"), *[i for i in impls_ if i != "numba"]],
        capture_output=True,
        text=True,
        cwd=HERE,
    )
    print(out.stdout)
    save("equal", {"stdout": out.stdout, "rc": out.returncode})


def part_speed(impls_, rounds):
    res = {i: {"1": [], "2": [], "cpu1": [], "cpu2": []} for i in impls_}
    loads = []
    for r in range(rounds):
        loads.append(uptime())
        for i in impls_:
            got = child(["speed", i])
            for th in ("1", "2", "cpu1", "cpu2"):
                res[i][th].append(statistics.median(got[th]))
        print(
            f"round {r}: "
            + ", ".join(
                f"{i} {res[i]['1'][-1] * 1e3:.1f}/{res[i]['2'][-1] * 1e3:.1f} ms" for i in impls_
            )
        )
    loads.append(uptime())
    summary = {
        i: {
            th: {
                "median_of_round_medians_ms": statistics.median(v) * 1e3,
                "round_medians_ms": [x * 1e3 for x in v],
            }
            for th, v in res[i].items()
        }
        for i in impls_
    }
    save("speed", {"calls_per_round": CALLS, "rounds": rounds, "uptime": loads, "results": summary})
    for i in impls_:
        s = {k: v["median_of_round_medians_ms"] for k, v in summary[i].items()}
        print(
            f"speed {i:9s} 1 thread {s['1']:.1f} ms (cpu {s['cpu1']:.1f})"
            f"  2 threads {s['2']:.1f} ms (cpu {s['cpu2']:.1f})"
        )


def callgrind_once(impl):
    d = tempfile.mkdtemp(prefix="cg-", dir="/tmp")
    cmd = [
        "valgrind",
        "--tool=callgrind",
        "--instr-atstart=no",
        f"--callgrind-out-file={d}/cg.out",
        PY,
        os.path.abspath(__file__),
        "_child",
        "callgrind",
        impl,
    ]
    subprocess.run(
        cmd,
        check=True,
        capture_output=True,
        text=True,
        cwd=HERE,
        env=dict(os.environ, PYTHONHASHSEED="0"),
    )
    dumps = sorted(f for f in os.listdir(d) if f.startswith("cg.out."))
    total = None
    for f in dumps:  # the dump made by cg_stop (trigger "fit")
        text = open(os.path.join(d, f)).read()
        if "Client Request: fit" in text or "fit" in text.split("\n", 20)[-1]:
            for line in text.splitlines():
                if line.startswith("totals:") or line.startswith("summary:"):
                    total = int(line.split()[1])
    shutil.rmtree(d)
    return total


def part_callgrind(impls_):
    so = os.path.join(HERE, "cg", "cgctl.so")
    if not os.path.exists(so):  # the client requests that bracket the counted call
        subprocess.run(
            ["gcc", "-O2", "-shared", "-fPIC", "-o", so, os.path.join(HERE, "cg", "cgctl.c")],
            check=True,
        )
    res = {}
    for i in impls_:
        t = time.perf_counter()
        res[i] = [callgrind_once(i), callgrind_once(i)]
        print(f"callgrind {i:9s} Ir {res[i]} ({time.perf_counter() - t:.0f} s)")
    save("callgrind", res)


def part_import(impls_, n=11):
    res = {i: {"import": [], "first_call": []} for i in impls_}
    for _ in range(n):
        for i in impls_:
            got = child(["import", i])
            for k in got:
                res[i][k].append(got[k])
    summary = {
        i: {k + "_ms": statistics.median(v) * 1e3 for k, v in res[i].items()} for i in impls_
    }
    save("import", {"processes": n, "uptime": uptime(), "results": summary, "raw": res})
    for i in impls_:
        s = summary[i]
        print(f"import {i:9s} {s['import_ms']:.2f} ms + first call {s['first_call_ms']:.2f} ms")


CPU = {}  # the CPU seconds (user + sys, all processes) of each timed command, by wall time


def timed(cmd, **kw):
    """Wall seconds of ``cmd``; its children's CPU seconds go to CPU[wall]."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, text=True, **kw)
    wall = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU[wall] = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return wall


def compile_one(build, suffix):
    """Seconds to rerun the compile command of the one source ending in ``suffix`` (from
    the build's compile_commands.json)."""
    cmds = json.load(open(os.path.join(build, "compile_commands.json")))
    c = next(c for c in cmds if c["file"].endswith(suffix))
    return timed(c["command"], shell=True, cwd=c["directory"])


def part_build(rounds):
    env = dict(os.environ, PATH=os.path.join(PROTO_VENV, "bin") + ":" + os.environ["PATH"])
    res = {"cython": [], "nanobind_main": [], "nanobind_port": []}
    for _ in range(rounds):
        with tempfile.TemporaryDirectory(dir="/tmp") as d:
            src = os.path.join(d, "src")
            shutil.copytree(
                os.path.join(HERE, "cython"), src, ignore=shutil.ignore_patterns("build*", "*.so")
            )
            setup = timed(["meson", "setup", os.path.join(d, "b"), src], env=env)
            comp = timed(["meson", "compile", "-C", os.path.join(d, "b")], env=env)
            cc = compile_one(os.path.join(d, "b"), "_fit.pyx.c")
            res["cython"].append(
                {
                    "setup": setup,
                    "build": comp,
                    "one_c_file": cc,
                    "build_cpu": CPU[comp],
                    "one_c_file_cpu": CPU[cc],
                }
            )
        for key, tree in (("nanobind_main", MAIN), ("nanobind_port", NB_SRC)):
            if not os.path.isdir(tree):
                continue
            with tempfile.TemporaryDirectory(dir="/tmp") as d:
                setup = timed(
                    [
                        "cmake",
                        "-S",
                        tree,
                        "-B",
                        d,
                        "-G",
                        "Ninja",
                        f"-DPython_EXECUTABLE={PY}",
                        "-DCMAKE_EXPORT_COMPILE_COMMANDS=ON",
                    ]
                )
                comp = timed(["cmake", "--build", d])
                cc = compile_one(d, "src/native/kernels.cpp")
                res[key].append(
                    {
                        "setup": setup,
                        "build": comp,
                        "kernels_cpp": cc,
                        "build_cpu": CPU[comp],
                        "kernels_cpp_cpu": CPU[cc],
                    }
                )
        print({k: v[-1] for k, v in res.items() if v})
    save("build", {"uptime": uptime(), "results": res})


def so_sizes(whl):
    with zipfile.ZipFile(whl) as z:
        infos = [i for i in z.infolist() if i.filename.endswith(".so")]
        out = []
        for i in infos:
            with tempfile.TemporaryDirectory() as d:
                p = z.extract(i, d)
                subprocess.run(["strip", "--strip-unneeded", p], check=True)
                out.append(
                    {
                        "name": i.filename,
                        "bytes": i.file_size,
                        "zipped": i.compress_size,
                        "stripped": os.path.getsize(p),
                    }
                )
        return out


def part_wheel():
    env = dict(os.environ, PATH=os.path.join(PROTO_VENV, "bin") + ":" + os.environ["PATH"])
    wd = tempfile.mkdtemp(prefix="wheels-", dir="/tmp")
    res = {}
    t = timed(
        [
            os.path.join(PROTO_VENV, "bin", "python"),
            "-m",
            "pip",
            "wheel",
            "--no-build-isolation",
            "--no-deps",
            "-w",
            wd,
            os.path.join(HERE, "cython"),
        ],
        env=env,
    )
    # main's own build/ is its helpers' incremental build: this wheel builds elsewhere.
    with tempfile.TemporaryDirectory(dir="/tmp") as bd:
        t2 = timed(
            [
                PY,
                "-m",
                "pip",
                "wheel",
                "--no-build-isolation",
                "--no-deps",
                "-w",
                wd,
                "--config-settings=build-dir=" + bd,
                ".",
            ],
            cwd=MAIN,
        )
    for f in sorted(os.listdir(wd)):
        p = os.path.join(wd, f)
        res[f] = {"bytes": os.path.getsize(p), "so": so_sizes(p)}
    res["pip_wheel_seconds"] = {"cython": t, "nanobind_main": t2}
    dest = os.path.join(HERE, "wheels")
    os.makedirs(dest, exist_ok=True)
    for f in os.listdir(wd):
        shutil.copy(os.path.join(wd, f), dest)
    shutil.rmtree(wd)
    save("wheel", res)
    print(json.dumps(res, indent=1))


def part_gil(impls_, rounds):
    # cython-holds-gil: the same kernel keeping the GIL, what "holds it" reads as here.
    names = [*impls_, "cython-holds-gil"]
    res = {i: [child(["gil", i]) for _ in range(rounds)] for i in names}
    save("gil", {"uptime": uptime(), "results": res})
    for i in names:
        print(
            f"gil {i:9s} busy/idle "
            + ", ".join(f"{r['busy']}/{r['idle']} = {r['ratio']:.2f}" for r in res[i])
        )


def part_summary():
    """results/summary.md: the table of REPORT.md from the results/*.json."""

    def load(part):
        f = os.path.join(RESULTS, part + ".json")
        return json.load(open(f)) if os.path.exists(f) else None

    cols = ["numba", "cython", "nanobind"]
    rows = []
    sp = load("speed")
    if sp:
        r = sp["results"]

        def cell(i, k):
            return f"{r[i][k]['median_of_round_medians_ms']:.1f}" if i in r else "-"

        for k, label in (
            ("1", "fit, 1 thread, wall ms"),
            ("cpu1", "fit, 1 thread, CPU ms"),
            ("2", "fit, 2 threads, wall ms"),
            ("cpu2", "fit, 2 threads, CPU ms"),
        ):
            rows.append([label] + [cell(i, k) for i in cols])
    cg = load("callgrind")
    if cg:
        rows.append(
            ["callgrind Ir, one call (two runs)"]
            + [" / ".join(f"{x / 1e6:.3f} M" for x in cg[i]) if i in cg else "-" for i in cols]
        )
    im = load("import")
    if im:
        r = im["results"]
        rows.append(
            ["import, ms (numpy already in)"]
            + [f"{r[i]['import_ms']:.1f}" if i in r else "-" for i in cols]
        )
        rows.append(
            ["first call (numba: cached kernel load), ms"]
            + [f"{r[i]['first_call_ms']:.2f}" if i in r else "-" for i in cols]
        )
    gl = load("gil")
    if gl:
        r = gl["results"]

        def ratio(i):
            return statistics.median(x["ratio"] for x in r[i]) if i in r else None

        rows.append(
            [f"GIL: counter busy/idle (holds-GIL control {ratio('cython-holds-gil'):.2f})"]
            + [f"{ratio(i):.2f}" if i in r else "-" for i in cols]
        )
    bd = load("build")
    if bd:
        r = bd["results"]

        def med(key, field):
            v = [x[field] for x in r.get(key, []) if field in x]
            return statistics.median(v) if v else None

        def b(key, field):
            w, c = med(key, field), med(key, field + "_cpu")
            return "-" if w is None else (f"{w:.0f} s" + (f" ({c:.0f} s CPU)" if c else ""))

        rows.append(
            [
                "clean build (Cython: meson compile; nanobind: cmake --build, whole _core)",
                "-",
                b("cython", "build"),
                b("nanobind_main", "build"),
            ]
        )
        rows.append(
            [
                "one source file compiled (Cython: _fit.pyx.c; C++: kernels.cpp)",
                "-",
                b("cython", "one_c_file"),
                b("nanobind_main", "kernels_cpp"),
            ]
        )
    wh = load("wheel")
    if wh:
        w = {k.split("-")[0]: v for k, v in wh.items() if k.endswith(".whl")}

        def wcell(name):
            if name not in w:
                return "-"
            so = w[name]["so"][0]
            return (
                f"{w[name]['bytes'] / 1024:.0f} KiB wheel; .so {so['bytes'] / 1024:.0f} "
                f"KiB ({so['stripped'] / 1024:.0f} stripped, {so['zipped'] / 1024:.0f} "
                "zipped)"
            )

        rows.append(["wheel", "-", wcell("fitproto"), wcell("fiberfill")])
    out = [
        "| measure | numba | Cython + OpenMP (meson-python) | C++17 + nanobind "
        "(scikit-build-core) |",
        "|---|---|---|---|",
    ]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    if sp:
        r = sp["results"]
        extra = [i for i in r if i not in cols]
        if extra:
            out += [
                "",
                "| variant | 1 thread wall / CPU ms | 2 threads wall / CPU ms |",
                "|---|---|---|",
            ]
            for i in extra:
                v = {k: r[i][k]["median_of_round_medians_ms"] for k in r[i]}
                out.append(
                    f"| {i} | {v['1']:.1f} / {v['cpu1']:.1f} | {v['2']:.1f} / {v['cpu2']:.1f} |"
                )
        out += [
            "",
            "Load during the speed rounds: "
            + "; ".join(u.split("load average:")[1].strip() for u in sp["uptime"]),
        ]
    text = "\n".join(out) + "\n"
    os.makedirs(RESULTS, exist_ok=True)
    open(os.path.join(RESULTS, "summary.md"), "w").write(text)
    print(text)


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "_child":
        mode, impl = sys.argv[2], sys.argv[3]
        out = {
            "speed": child_speed,
            "callgrind": child_callgrind,
            "import": child_import,
            "gil": child_gil,
        }[mode](impl)
        print(json.dumps(out))
        return
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "parts",
        nargs="*",
        default=["equal", "speed", "callgrind", "import", "gil", "build", "wheel", "summary"],
    )
    ap.add_argument("--impls", default="numba,cython,nanobind")
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    impls_ = a.impls.split(",")
    print("load:", uptime())
    for p in a.parts:
        if p == "equal":
            part_equal(impls_)
        elif p == "speed":
            part_speed(impls_, a.rounds)
        elif p == "callgrind":
            part_callgrind(impls_)
        elif p == "import":
            part_import(impls_)
        elif p == "gil":
            part_gil(impls_, a.rounds)
        elif p == "build":
            part_build(a.rounds)
        elif p == "wheel":
            part_wheel()
        elif p == "summary":
            part_summary()
    print("load:", uptime())


if __name__ == "__main__":
    main()
