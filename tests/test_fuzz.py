"""Hostile and careless input, generated from fixed seeds: every case ends with the
documented exit code, at most one line on stderr, no traceback, no file left behind, and
every file that was there before (the input, an earlier output) byte-identical.

The families follow issue 11: meshes, numbers and argument vectors, recipes, saved
aggregates, outputs, the grid cache and the environment. Cases run in-process through
``cli.main`` (a few as real subprocesses, for what only a fresh interpreter shows); each
one is small (a 16-cell grid, a handful of fibers). docs/reliability.md lists what they
promise.
"""

from __future__ import annotations

import io
import json
import os
import random
import struct
import subprocess
import sys
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

import fiberfill as ff
from fiberfill import cli

ROOT = Path(__file__).resolve().parents[1]
FAIL = {2}
EITHER = {0, 2}  # generated cases whose input may still be valid (a truncated OBJ)
# Cheap fills: the work of any case is bounded by these.
SMALL = ["-n", "4", "--resolution", "16", "--vertices", "8", "--seed", "1", "--max-moves", "20"]


@dataclass
class Case:
    """One hostile run: ``argv`` in a folder holding ``files``; ``expect`` exit codes."""

    id: str
    argv: list
    files: dict = field(default_factory=dict)
    expect: set = field(default_factory=lambda: set(FAIL))
    special: str | None = None  # folder, fifo, devnull link, hard/sym links, ...
    says: str | None = None  # a phrase the error must contain
    outputs: tuple = ()  # files a success writes (checked complete, old ones replaced)


# --------------------------------------------------------------------------- assets


def _sphere_bytes():
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=1, radius=20.0)
    out = {}
    for suffix in (".obj", ".ply", ".off", ".stl", ".glb"):
        out[suffix] = m.export(file_type=suffix[1:])
        if isinstance(out[suffix], str):
            out[suffix] = out[suffix].encode()
    m.invert()
    out["inside-out.obj"] = m.export(file_type="obj").encode()
    return out


MESH = _sphere_bytes()


def _obj(vertices, faces):
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in vertices]
    lines += ["f " + " ".join(str(i) for i in f) for f in faces]
    return ("\n".join(lines) + "\n").encode()


TET = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
TET_F = [(1, 3, 2), (1, 2, 4), (1, 4, 3), (2, 3, 4)]


def _tet(scale=1.0, shift=0.0, bad=None):
    v = [tuple(c * scale + shift for c in p) for p in TET]
    if bad is not None:
        v[1] = (bad, 0.0, 0.0)
    return _obj(v, TET_F)


def _npz_bytes():
    import tempfile

    agg = ff.fill(ff.builtin("sphere"), 6, length=8, n_vertices=8, resolution=16, rng=1)
    folder = tempfile.mkdtemp(prefix="fiberfill-fuzz-")
    path = Path(folder) / "a.npz"
    ff.write(agg, path)
    data = path.read_bytes()
    path.unlink()
    os.rmdir(folder)
    return data


NPZ = _npz_bytes()


def _npz_with(**changes):
    """The valid aggregate with members replaced (None drops one), as npz bytes."""
    with np.load(io.BytesIO(NPZ)) as d:
        arrays = {k: d[k] for k in d.files}
    for k, v in changes.items():
        if v is None:
            arrays.pop(k, None)
        else:
            arrays[k] = v
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _npz_raw(members: dict[str, bytes]):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    return buf.getvalue()


def _npy(a):
    b = io.BytesIO()
    np.save(b, a, allow_pickle=True)
    return b.getvalue()


def _lying_member(shape, descr="<i8", body=b""):
    """An .npy member whose header claims ``shape`` but holds only ``body``."""
    b = io.BytesIO()
    np.lib.format.write_array_header_1_0(b, {"descr": descr, "fortran_order": False,
                                             "shape": shape})  # fmt: skip
    return b.getvalue() + body


RECIPE = """name = "fuzz"
[[kind]]
name = "a"
proportion = 0.7
crimp = "t2d"
length = 6.0
vertices = 8
radius = 0.05
color = [0.5, 0.5, 0.5]

[[kind]]
name = "b"
proportion = 0.3
crimp = {phi = [0, 36], theta = [0, 10]}
length = {median = 5.0, sigma = 0.3, min = 2.0, max = 8.0}
"""


# --------------------------------------------------------------------------- cases


def mesh_cases(rng: random.Random) -> list[Case]:
    cases = []
    fill = ["fill"]

    def add(id, name, data, expect=FAIL, extra=(), says=None):
        cases.append(Case(f"mesh-{id}", fill + [name, *SMALL, *extra, "-o", "out.npz"],
                          {name: data, "out.npz": b"old"}, set(expect), says=says))  # fmt: skip

    for suffix in (".obj", ".ply", ".off", ".stl", ".glb"):
        good = MESH[suffix]
        add(f"empty{suffix}", f"m{suffix}", b"", says="empty")
        for k in range(3):
            add(f"random{k}{suffix}", f"m{suffix}", rng.randbytes(rng.choice([7, 300, 4000])))
        for k in range(5):
            cut = rng.randrange(1, len(good))
            add(f"cut{k}{suffix}", f"m{suffix}", good[:cut], EITHER)
        for k in range(3):
            b = bytearray(good)
            for _ in range(rng.randrange(1, 8)):
                b[rng.randrange(len(b))] = rng.randrange(256)
            add(f"flip{k}{suffix}", f"m{suffix}", bytes(b), EITHER)
    # Issue 11, items 6, 10, 12, 22, 23, 25: one line each, never a crash.
    add("coords-1e306", "big.obj", _tet(1e306), says="coordinates")
    add("coords-1e308", "big.obj", _tet(1e308), says="coordinates")
    add("coords-1e154", "big.obj", _tet(1e154), says="coordinates")
    add("tiny-1e-300", "tiny.obj", _tet(1e-300), says="across")
    add("far-away", "far.obj", _tet(1.0, 1e14), says="coordinates")
    add("nan-vertex", "nan.obj", _tet(bad=float("nan")))
    add("inf-vertex", "inf.obj", _tet(bad=float("inf")))
    add("face-out-of-range", "f.obj", _obj(TET, [(1, 2, 9)]))
    add("three-vertices", "t.obj", _obj(TET[:3], [(1, 2, 3)]))
    add("flat", "flat.obj", _obj([(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0)],
                                 [(1, 2, 3), (2, 4, 3)]))  # fmt: skip
    add("inside-out", "inv.obj", MESH["inside-out.obj"], says="inside out")
    add("off-claims-1e12", "h.off", b"OFF\n1000000000000 1 0\n0 0 0\n", says="not a valid OFF")
    add("off-negative", "h.off", b"OFF\n-5 -1 0\n0 0 0\n")
    add("off-header-only", "h.off", b"OFF\n")
    add("glb-header-only", "h.glb", b"glTF\x02\x00\x00\x00\x0c\x00\x00\x00")
    # trimesh reads it as an empty STL or fails on it, by which loaders are installed.
    add("stl-garbage", "g.stl", bytes(range(256)) * 3, says="g.stl")
    add("obj-text-garbage", "g.obj", "v a b c\nf x y z\n∞\n".encode())
    add("unknown-suffix", "m.xyz", b"1 2 3\n", says="suffix")
    for v in ("1e100", "1e20", "1e-300", "0", "-1", "nan", "inf"):
        add(f"scale-to-{v}", "m.obj", MESH[".obj"], extra=("--scale-to", v))
    cases.append(Case("mesh-missing", fill + ["nope.obj", *SMALL], says="does not exist"))
    cases.append(Case("mesh-folder", fill + ["d.obj", *SMALL], special="dir:d.obj",
                      says="folder"))  # fmt: skip
    cases.append(Case("mesh-fifo", fill + ["p.obj", *SMALL], special="fifo:p.obj",
                      says="not a regular file"))  # fmt: skip
    cases.append(Case("mesh-dev-zero", fill + ["/dev/zero", *SMALL], says="not a regular file"))
    return cases


# One bad value per option, the rest sane: each must be exit 2 with one line.
BAD_OPTIONS = {
    "-n": ["0", "-1", "abc", "1e3", ""],
    "--length": ["0", "-1", "nan", "inf", "1e9", "1e308", "abc", "-1e-3"],
    "--vertices": ["0", "1", "2", "x"],
    "--radius": ["-1", "nan", "-1e308"],
    "--seed": ["-5", "abc", "1.5", "-1e3"],
    "--margin": ["-1e6", "-1", "nan"],
    "--crimp": ["nosuch"],
    "--schedule": ["0", "-1", "nan", "abc"],
    "--max-moves": ["0", "-3"],
    "--step": ["-1", "0"],
    "--rot-step": ["-1", "1e308"],
    "--gap": ["-1"],
    "--fill": ["0", "-1", "2", "1e308"],
    "--density": ["-1", "0", "1e308"],
    "--resolution": ["0", "4", "100000", "7"],
    "--sdf": ["bad"],
    "--threads": ["0", "-1"],
    "--misfit": ["bad"],
    "--meters-per-unit": ["0", "-1"],
    "--up-axis": ["X"],
    "--preview-view": ["nowhere"],
}
# Odd but meaningful: these may run (exit 0) or be refused, never crash.
ODD_OPTIONS = {
    "--radius": ["1e200", "0"],
    "--margin": ["1e308", "0"],
    "--step": ["1e308", "1e-300"],
    "--crimp": [""],
    "--length": ["500", "1e-6"],
    "--gap": ["1e308"],
    "--max-moves": ["1"],
    "--schedule": ["1e308"],
}
BAD_PAIRS = {
    "--phi": [["1"], ["nan", "1"], ["1e308", "-1e308"], ["10", "5"]],
    "--theta": [["-1", "1e308"], ["a", "b"]],
    "--fuzz": [["2", "1"], ["-1", "1"], ["0.5", "-1"]],
}


def argv_cases(rng: random.Random) -> list[Case]:
    cases = []
    base = ["fill", "builtin:sphere", *SMALL[:-2]]  # no --max-moves: some cases set it
    for opt, values in BAD_OPTIONS.items():
        for v in values:
            extra = []
            if opt == "--preview-view":
                extra = ["--preview", "p.png"]
            argv = [*base, *extra, f"{opt}={v}" if v.startswith("-") else opt]
            if not v.startswith("-"):
                argv.append(v)
            cases.append(Case(f"argv{opt}={v}", argv + ["-o", "out.npz"], {"out.npz": b"old"}))
    for opt, values in ODD_OPTIONS.items():
        for v in values:
            argv = [*base, f"{opt}={v}", "-o", "out.npz"]
            cases.append(Case(f"argv-odd{opt}={v}", argv, {"out.npz": b"old"}, set(EITHER)))
    # The grid cap (item 7): refused before anything is built, naming what to change.
    cases.append(Case("argv-length-500-grid-cap", ["fill", "builtin:sphere", "--length", "500"],
                      says="--length"))  # fmt: skip
    for opt, values in BAD_PAIRS.items():
        for vs in values:
            cases.append(Case(f"argv{opt}={','.join(vs)}", [*base, opt, *vs, "-o", "out.npz"],
                              {"out.npz": b"old"}))  # fmt: skip
    # Issue 11, item 11: a negative number after a flag is a value, in any notation.
    cases.append(Case("argv-margin-space", [*base, "--margin", "-1e6"], says="margin"))
    for combo in (["-n", "5", "--fill", "0.01"], ["--crimp", "t2d", "--phi", "0", "1"],
                  ["--recipe", "house-dust", "--length", "3"], ["--strict"],
                  ["--tubes", "-o", "x.npz"], ["--tube-sides", "2", "-o", "x.obj"],
                  ["--tube-sides", "1000", "--tubes", "-o", "x.obj"],
                  ["--preview", "p.gif"], ["--bogus"], ["--recipe", "no-such-recipe"]):  # fmt: skip
        cases.append(Case(f"argv-combo{'_'.join(combo)}", base[:2] + combo))
    for argv in ([], ["nosuch"], ["fill", "a", "b"], ["info"], ["convert", "x.npz"],
                 ["cache", "nuke"], ["render"], ["presets", "--plot", "p.gif"]):  # fmt: skip
        cases.append(Case(f"argv-cmd{'_'.join(argv) or 'none'}", argv))
    # render: every option checked before Mitsuba starts.
    small_image = ["--width", "16", "--height", "16", "--samples", "1"]
    for opt in (["--radius=-1"], ["--radius=1e300"], ["--radius", "0"], ["--fov=-5"],
                ["--width", "100000"], ["--color", "2", "0", "0"], ["--view", "nowhere"],
                ["-o", "r.gif"], ["-o", "no/such/r.png"]):  # fmt: skip
        cases.append(Case(f"argv-render{'_'.join(opt)}",
                          ["render", "a.npz", "-o", "r.png", *small_image, *opt],
                          {"a.npz": NPZ}))  # fmt: skip
    # Random vectors: several hostile values at once; any may be the one refused.
    pool = [(o, v) for o, vs in BAD_OPTIONS.items() for v in vs if o != "--preview-view"]
    for k in range(40):
        picks = rng.sample(pool, rng.randrange(2, 5))
        argv = list(base)
        for o, v in picks:
            argv.append(f"{o}={v}")
        cases.append(Case(f"argv-random{k}", argv + ["-o", "out.npz"], {"out.npz": b"old"}))
    return cases


RECIPE_BAD = {
    "proportion": ["-1", "0", "1e308", "nan", "inf", '"a"', "[1]", "true"],
    "crimp": ['"nosuch"', "{phi = [0]}", "{phi = [0, 1], x = 1}", "5", "{theta = [nan, 1]}"],
    "length": [
        "0",
        "-2",
        "[5, 1]",
        "[1, 2, 3]",
        "{median = 5, sigma = 1000}",
        "{sigma = 1}",
        "{median = -1}",
        "{median = 5, bad = 1}",
        "1e9",
        "inf",
    ],
    "vertices": ["2", "0", "1.5", '"8"', "-8"],
    "radius": ["-1", "nan", '"x"', "[0.1]"],
    "color": ["[1, 2, 3]", "[0.5]", '"red"', "[-0.1, 0, 0]", "[nan, 0, 0]"],
    "name": ['""', "5", "[1]"],
}


def recipe_cases(rng: random.Random) -> list[Case]:
    cases = []
    # A recipe sets the vertex count of its kinds: --vertices beside it is refused.
    at = SMALL.index("--vertices")
    small = SMALL[:at] + SMALL[at + 2 : -2]

    def add(id, text, says=None):
        data = text.encode() if isinstance(text, str) else text
        cases.append(Case(f"recipe-{id}", ["fill", "builtin:sphere", *small, "--recipe",
                                           "r.toml", "-o", "out.npz"],
                          {"r.toml": data, "out.npz": b"old"}, says=says))  # fmt: skip

    lines = RECIPE.splitlines()
    for key, values in RECIPE_BAD.items():
        for v in values:
            at = next(i for i, ln in enumerate(lines) if ln.startswith(f"{key} ="))
            text = "\n".join(lines[:at] + [f"{key} = {v}"] + lines[at + 1 :]) + "\n"
            add(f"{key}={v}", text)
    kinds = "".join(f'[[kind]]\nname = "k{i}"\nlength = 3\n' for i in range(1001))
    add("1001-kinds", kinds, says="at most")
    add("deep-arrays", "x = " + "[" * 3000 + "]" * 3000 + "\n")
    add("deep-tables", "[[kind]]\nlength = " + "{a = " * 3000 + "1" + "}" * 3000 + "\n")
    add("two-huge-proportions", '[[kind]]\nname="a"\nproportion=1e308\nlength=3\n'
        '[[kind]]\nname="b"\nproportion=1e308\nlength=3\n', says="proportion")  # fmt: skip
    add("not-utf8", b'name = "\xff\xfe"\n[[kind]]\nlength = 3\n')
    add("not-toml", "[[kind]\nlength = = 3\n")
    add("no-kinds", 'name = "x"\n', says="kind")
    add("unknown-top", "bogus = 1\n[[kind]]\nlength = 3\n", says="unknown key")
    add("unknown-kind-key", "[[kind]]\nlength = 3\nwool = true\n", says="unknown key")
    add("same-name-twice", '[[kind]]\nname="a"\n[[kind]]\nname="a"\n', says="twice")
    add("kind-not-table", "kind = [1, 2]\n")
    add("random-bytes", rng.randbytes(500))
    add("too-big", "# " + "x" * (1 << 20) + "\n[[kind]]\nlength = 3\n", says="at most")
    for k in range(15):
        key = rng.choice(sorted(RECIPE_BAD))
        v = rng.choice(RECIPE_BAD[key])
        at = [i for i, ln in enumerate(lines) if ln.startswith(f"{key} =")]
        i = rng.choice(at)
        text = "\n".join(lines[:i] + [f"{key} = {v}"] + lines[i + 1 :]) + "\n"
        add(f"random{k}-{key}", text)
    cases.append(Case("recipe-folder", ["fill", "--recipe", "r.toml"], special="dir:r.toml"))
    return cases


def npz_cases(rng: random.Random) -> list[Case]:
    cases = []
    with np.load(io.BytesIO(NPZ)) as d:
        good = {k: d[k] for k in d.files}
    F, V = len(good["counts"]), len(good["points"])

    def add(id, data, says=None, commands=("info", "convert")):
        for cmd in commands:
            argv = ["info", "a.npz"] if cmd == "info" else ["convert", "a.npz", "out.obj"]
            cases.append(Case(f"npz-{id}-{cmd}", argv, {"a.npz": data, "out.obj": b"old"},
                              says=says))  # fmt: skip

    nan_points = good["points"].copy()
    nan_points[3, 1] = np.nan
    # Issue 11, items 9, 14, 21.
    add("format-version-array", _npz_with(format_version=np.array([1, 2])))
    add("format-version-text", _npz_with(format_version=np.array("1")))
    add("format-version-future", _npz_with(format_version=np.array(99)), says="upgrade")
    add("params-list", _npz_with(params=np.array("[1, 2]")), says="params")
    add("params-not-json", _npz_with(params=np.array("{nope")), says="params")
    add("params-shape-list", _npz_with(params=np.array('{"shape": [1]}')))
    add("measures-string", _npz_with(measures=np.array('"abc"')), says="measures")
    add("measures-typed", _npz_with(measures=np.array('{"fibers": {"a": 1}}')))
    add("measures-number-array", _npz_with(measures=np.array([1.0, 2.0])))
    add("nan-points", _npz_with(points=nan_points), says="NaN")
    add("negative-radii", _npz_with(radii=-good["radii"]), says="negative")
    add("infinite-radii", _npz_with(radii=np.full(F, np.inf)))
    add("negative-lengths", _npz_with(lengths=-good["lengths"]))
    add("radii-short", _npz_with(radii=good["radii"][:-1]), says="shape")
    add("points-2d", _npz_with(points=good["points"][:, :2]))
    add("points-text", _npz_with(points=np.array(["a"] * 3)))
    add("counts-one", _npz_with(counts=np.ones(F, np.int64), points=good["points"][:F]))
    add("counts-sum-wrong", _npz_with(counts=good["counts"] + 1))
    add("counts-float", _npz_with(counts=good["counts"].astype(float)))
    add("colors-out-of-range", _npz_with(colors=np.full((F, 3), 2.0, np.float32)))
    add("kinds-negative", _npz_with(kinds=np.full(F, -1, np.int32)))
    add("no-points", _npz_with(points=None), says="no points")
    add("no-counts", _npz_with(counts=None))
    add("pickled-params", _npz_raw({**{f"{k}.npy": _npy(v) for k, v in good.items()},
                                    "params.npy": _npy(np.array([{"a": 1}], dtype=object))}),
        says="never unpickled")  # fmt: skip
    add("random-bytes", rng.randbytes(5000), says="not a fiberfill aggregate")
    add("empty-file", b"", says="not a fiberfill aggregate")
    add("empty-zip", _npz_raw({}), says="no points")
    add("zip-bomb-counts", _npz_raw({**{f"{k}.npy": _npy(v) for k, v in good.items()},
                                     "counts.npy": _lying_member((600_000_000,))}),
        says="zip directory")  # fmt: skip
    add("zip-bomb-points", _npz_raw({**{f"{k}.npy": _npy(v) for k, v in good.items()},
                                     "points.npy": _lying_member((2_000_000_000, 3), "<f8")}),
        says="zip directory")  # fmt: skip
    add(
        "lying-radii",
        _npz_raw(
            {
                **{f"{k}.npy": _npy(v) for k, v in good.items()},
                "radii.npy": _lying_member((F,), "<f8", b"\0" * 8),
            }
        ),
    )
    add("not-npy-member", _npz_raw({**{f"{k}.npy": _npy(v) for k, v in good.items()},
                                    "points.npy": b"not numpy"}))  # fmt: skip
    for k in range(8):
        cut = rng.randrange(1, len(NPZ))
        add(f"cut{k}", NPZ[:cut], commands=("info",))
    for k in range(8):
        b = bytearray(NPZ)
        for _ in range(rng.randrange(1, 5)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        cases.append(Case(f"npz-flip{k}", ["info", "a.npz"], {"a.npz": bytes(b)}, set(EITHER)))
    cases.append(Case("npz-folder", ["info", "d.npz"], special="dir:d.npz"))
    cases.append(Case("npz-wrong-suffix", ["info", "a.txt"], {"a.txt": NPZ}, says="reads"))
    del V
    return cases


def _hair(n_strands, n_points, flags, d_seg=0, body=b""):
    from fiberfill.io.hair import HEADER

    head = HEADER.pack(b"HAIR", n_strands, n_points, flags, d_seg, 0.1, 1.0, 1, 1, 1, b"")
    return head + body


def hair_cases(rng: random.Random) -> list[Case]:
    from fiberfill.io.hair import POINTS_BIT, SEGMENTS_BIT, THICKNESS_BIT

    cases = []

    def add(id, data, says=None, expect=FAIL):
        cases.append(Case(f"hair-{id}", ["convert", "a.hair", "out.npz"],
                          {"a.hair": data, "out.npz": b"old"}, set(expect), says=says,
                          outputs=("out.npz",)))  # fmt: skip

    good = _hair(2, 6, SEGMENTS_BIT | POINTS_BIT, body=struct.pack("<2H", 2, 2)
                 + np.arange(18, dtype="<f4").tobytes())  # fmt: skip
    nan = bytearray(good)
    nan[-4:] = np.array([np.nan], "<f4").tobytes()
    # Issue 11, item 20: 228 bytes that claimed 4 billion strands took all the memory.
    add("228-bytes-4e9-strands", _hair(2**32 - 1, 2**32 - 1, POINTS_BIT, 1, bytes(100)),
        says="truncated")  # fmt: skip
    add("claims-more-points", _hair(10, 10**9, SEGMENTS_BIT | POINTS_BIT, body=bytes(64)))
    add("segments-disagree", _hair(2, 7, POINTS_BIT, 2, bytes(84)), says="header says")
    add("no-points", _hair(1, 2, SEGMENTS_BIT), says="no points")
    add("thickness-short", _hair(2, 6, SEGMENTS_BIT | POINTS_BIT | THICKNESS_BIT,
                                 body=good[128:]), says="truncated")  # fmt: skip
    add("nan-point", bytes(nan), says="NaN")
    add("short-header", b"HAIR" + bytes(50), says="header")
    add("not-hair", b"HAIX" + bytes(200), says="HAIR")
    add("one-point-strands", _hair(2, 2, SEGMENTS_BIT | POINTS_BIT,
                                   body=bytes(4) + bytes(24)))  # fmt: skip
    for k in range(6):
        b = bytearray(good)
        b[rng.randrange(len(b))] = rng.randrange(256)
        add(f"flip{k}", bytes(b), expect=EITHER)
    add("good", good, expect={0})
    return cases


def output_cases(rng: random.Random) -> list[Case]:
    cases = []
    mesh = {"s.obj": MESH[".obj"], "s.ply": MESH[".ply"], "s.glb": MESH[".glb"]}
    fill = ["fill", *SMALL]
    # Issue 11, items 1-4, 23, 24.
    for suffix in (".obj", ".ply", ".glb"):
        name = f"s{suffix}"
        cases.append(Case(f"out-is-input{suffix}", ["fill", name, *SMALL, "-o", name], mesh,
                          says="is the input"))  # fmt: skip
        cases.append(Case(f"out-alias-input{suffix}", ["fill", name, *SMALL, "-o", "x.npz",
                                                       "-o", f"sub/../{name}"], mesh,
                          special="dir:sub", says="is the input"))  # fmt: skip
    cases.append(Case("out-hard-link-input", ["fill", "s.obj", *SMALL, "-o", "h.obj"], mesh,
                      special="hardlink:s.obj:h.obj", says="is the input"))  # fmt: skip
    cases.append(Case("out-symlink-input", ["fill", "s.obj", *SMALL, "-o", "l.obj"], mesh,
                      special="symlink:s.obj:l.obj", says="is the input"))  # fmt: skip
    cases.append(Case("out-convert-onto-input", ["convert", "a.npz", "b.obj", "a.npz"],
                      {"a.npz": NPZ, "b.obj": b"old"}, says="is the input"))  # fmt: skip
    cases.append(Case("out-hair-limit-after-npz", ["fill", "builtin:sphere", "-n", "2",
                                                   "--vertices", "70000", "--resolution", "16",
                                                   "--max-moves", "1", "--seed", "1",
                                                   "-o", "a.npz", "-o", "a.hair"],
                      {"a.npz": b"old", "a.hair": b"old"}, says="HAIR"))  # fmt: skip
    cases.append(Case("out-convert-hair-limit", ["convert", "big.npz", "a.npz", "a.hair"],
                      {"big.npz": None, "a.npz": b"old", "a.hair": b"old"}, says="HAIR",
                      special="bignpz:big.npz"))  # fmt: skip
    cases.append(Case("out-devnull", [*fill, "-o", "null.npz"], special="devnull:null.npz",
                      says="not a regular file"))  # fmt: skip
    cases.append(Case("out-fifo", [*fill, "-o", "p.npz"], special="fifo:p.npz",
                      says="not a regular file"))  # fmt: skip
    cases.append(Case("out-folder", [*fill, "-o", "d.npz"], special="dir:d.npz", says="folder"))
    cases.append(Case("out-side-file-folder", [*fill, "-o", "s.xml"],
                      special="dir:s_curves.txt", says="folder"))  # fmt: skip
    cases.append(Case("out-side-file-fifo", ["convert", "a.npz", "s.xml", "s.obj"],
                      {"a.npz": NPZ, "s.obj": b"old"}, special="fifo:s_curves.txt"))  # fmt: skip
    cases.append(Case("out-missing-folder", [*fill, "-o", "no/such/x.npz"], says="folder"))
    cases.append(Case("out-unknown-suffix", [*fill, "-o", "x.docx"], says="suffix"))
    cases.append(Case("out-no-suffix", [*fill, "-o", "x"], says="suffix"))
    cases.append(Case("out-named-twice", [*fill, "-o", "x.npz", "-o", "./x.npz"],
                      says="name each file once"))  # fmt: skip
    cases.append(Case("out-name-too-long", [*fill, "-o", "a" * 300 + ".npz"], says="bytes"))
    cases.append(Case("out-name-251", [*fill, "-o", "a" * 247 + ".npz"], expect={0},
                      outputs=("a" * 247 + ".npz",)))  # fmt: skip
    cases.append(Case("out-strict-writes-nothing",
                      ["fill", "builtin:sphere", "--resolution", "16", "--length", "40",
                       "--vertices", "8", "--radius", "1.5", "--fill", "0.3", "--no-overlap",
                       "--seed", "1", "--max-moves", "5", "--misfit", "drop", "--strict",
                       "-o", "s.npz"], {"s.npz": b"old"}, expect={3}))  # fmt: skip
    cases.append(Case("out-preview-bad-view", [*fill, "-o", "x.npz", "--preview", "p.png",
                                               "--preview-view", "sideways"],
                      {"x.npz": b"old"}))  # fmt: skip
    cases.append(Case("out-render-onto-input", ["render", "a.png", "-o", "a.png"],
                      {"a.png": b"png"}))  # fmt: skip
    cases.append(Case("out-info-plot-folder", ["info", "a.npz", "--plot", "d.png"],
                      {"a.npz": NPZ}, special="dir:d.png", says="folder"))  # fmt: skip
    # Good runs through the same checks: every output new and complete, side files named.
    for suffix in (".npz", ".obj", ".ply", ".hair", ".pbrt", ".glb", ".usda"):
        cases.append(Case(f"out-ok{suffix}", [*fill, "-o", f"x{suffix}", "-o", "y.npz"],
                          {f"x{suffix}": b"old"}, expect={0},
                          outputs=(f"x{suffix}", "y.npz")))  # fmt: skip
    cases.append(Case("out-ok-xml-side-file", ["convert", "a.npz", "s.xml"],
                      {"a.npz": NPZ, "s_curves.txt": b"old"}, expect={0},
                      outputs=("s.xml", "s_curves.txt")))  # fmt: skip
    del rng
    return cases


def cache_cases(rng: random.Random) -> list[Case]:
    cases = []
    for k in range(6):
        cases.append(Case(f"cache-stale-temp{k}", ["cache", "info"], expect={0},
                          special=f"staletemp:{k}"))  # fmt: skip
    for kind in ("list", "meta-list", "shape-text", "origin-text", "h-null", "sha-number",
                 "dtype-list", "random"):  # fmt: skip
        cases.append(Case(f"cache-header-{kind}", ["fill", "s.obj", *SMALL, "-o", "x.npz"],
                          {"s.obj": MESH[".obj"]}, expect={0}, special=f"badcache:{kind}",
                          outputs=("x.npz",)))  # fmt: skip
    del rng
    return cases


# Issue 25 (the third round), one row a case: id, argv, files, exit codes, phrase, special.
DV = {"dv.npy": _npy(np.ones((4, 4, 4))), "dv.json": b'{"bounds": [[-30, -30, -30], [30, 30, 30]]}'}
ROUND3 = [
    ("r3-side-file-is-input-json", ["fill", "builtin:sphere", *SMALL, "--density-volume",
                                    "dv.npy", "-o", "dv.tif", "--voxel-size", "1"],
     DV, FAIL, "is the input", None),
    # The cache folder is someone's own: its files survive (an old dotfile, a Medit .mesh).
    ("r3-cache-clear-foreign-mesh", ["cache", "clear"], {}, FAIL, "does not look like",
     "cachefile:abc.mesh"),
    ("r3-cache-clear-foreign-grid-name", ["cache", "clear"], {}, FAIL, "does not look like",
     f"cachefile:{'ab' * 32}.sdfgrid"),
    # Only regular files are read, each under a cap: no /dev/zero, no FIFO waiting forever.
    ("r3-batch-dev-zero", ["batch", "/dev/zero", "-o", "OUT"], {}, FAIL, "not a regular file",
     None),
    ("r3-batch-jobs-fifo", ["batch", "j.toml", "-o", "OUT"], {}, FAIL, "not a regular file",
     "fifo:j.toml"),
    ("r3-batch-jobs-zero-link", ["batch", "j.toml", "-o", "OUT"], {}, FAIL,
     "not a regular file", "devzero:j.toml"),
    ("r3-batch-jobs-folder", ["batch", "j.toml", "-o", "OUT"], {}, FAIL, "folder", "dir:j.toml"),
    ("r3-density-volume-zero-link", ["fill", "builtin:sphere", *SMALL, "--density-volume",
                                     "dv.npy"], {}, FAIL, "not a regular file",
     "devzero:dv.npy"),
    ("r3-density-volume-fifo", ["fill", "builtin:sphere", *SMALL, "--density-volume",
                                "dv.npy"], {}, FAIL, "not a regular file", "fifo:dv.npy"),
    ("r3-density-sidecar-fifo", ["fill", "builtin:sphere", *SMALL, "--density-volume",
                                 "dv.npy"], {"dv.npy": DV["dv.npy"]}, FAIL,
     "not a regular file", "fifo:dv.json"),
    ("r3-aggregate-zero-link", ["info", "z.npz"], {}, FAIL, "not a regular file",
     "devzero:z.npz"),
    ("r3-aggregate-fifo", ["stats", "f.npz"], {}, FAIL, "not a regular file", "fifo:f.npz"),
    ("r3-recipe-zero-link", ["fill", "builtin:sphere", "--recipe", "r.toml"], {}, FAIL,
     "not a regular file", "devzero:r.toml"),
    ("r3-recipe-fifo", ["fill", "builtin:sphere", "--recipe", "r.toml"], {}, FAIL,
     "not a regular file", "fifo:r.toml"),
    ("r3-cached-grid-zero-link", ["fill", "s.obj", *SMALL, "-o", "x.npz"],
     {"s.obj": MESH[".obj"]}, {0}, None, "badcache:devzero"),
    ("r3-cached-grid-fifo", ["fill", "s.obj", *SMALL, "-o", "x.npz"],
     {"s.obj": MESH[".obj"]}, {0}, None, "badcache:fifo"),
    # Costs bounded up front against the shape (builtin:sphere is 50 across).
    ("r3-gap-100", ["fill", "builtin:sphere", *SMALL, "--no-overlap", "--gap", "100"], {},
     FAIL, "largest side", None),
    ("r3-gap-1e30", ["fill", "builtin:sphere", *SMALL, "--no-overlap", "--gap", "1e30"], {},
     FAIL, "largest side", None),
    ("r3-margin-1e30", ["fill", "builtin:sphere", *SMALL, "--margin", "1e30"], {}, FAIL,
     "margin", None),
    ("r3-margin-30", ["fill", "builtin:sphere", *SMALL, "--margin", "30"], {}, FAIL,
     "deeper than half", None),
    ("r3-turntable-million", ["render", "a.npz", "-o", "t.gif", "--turntable", "1000000",
                              "--width", "16", "--height", "16", "--samples", "1"],
     {"a.npz": NPZ}, FAIL, "at most 10000 frames", None),
    ("r3-turntable-samples", ["render", "a.npz", "-o", "t.gif", "--turntable", "5000",
                              "--width", "4000", "--height", "4000", "--samples", "1024"],
     {"a.npz": NPZ}, FAIL, "samples; the limit", None),
    ("r3-batch-workers-100000", ["batch", "j.toml", "-o", "OUT", "--workers", "100000"],
     {"j.toml": b"[[job]]\nshape = 'builtin:sphere'\ncount = 4\n"}, FAIL, "at most", None),
    ("r3-batch-threads-per-worker", ["batch", "j.toml", "-o", "OUT", "--workers", "2",
                                     "--threads-per-worker", "100000"],
     {"j.toml": b"[[job]]\nshape = 'builtin:sphere'\ncount = 4\n"}, FAIL, "LocalCluster",
     None),
    ("r3-batch-a-billion-seeds", ["batch", "j.toml", "-o", "OUT"],
     {"j.toml": b"[sweep]\nseeds = '0..999999999'\n"}, FAIL, "j.toml:2: ", None),
    # Numbers: one line, exit 2, before any array is sized by them.
    ("r3-stats-seed-negative", ["stats", "a.npz", "--seed", "-1"], {"a.npz": NPZ}, FAIL,
     "-1 must be in [0, 2^128)", None),
    ("r3-stats-cells-2000", ["stats", "a.npz", "--cells", "2000"], {"a.npz": NPZ}, FAIL,
     "from 2 to 256", None),
    ("r3-stats-probes-1e10", ["stats", "a.npz", "--probes", "10000000000"], {"a.npz": NPZ},
     FAIL, "from 100 to 10000000", None),
    ("r3-density-1e17", ["fill", "builtin:sphere", "--resolution", "16", "--density", "1e17"],
     {}, FAIL, "the largest is 2147483647", None),
    ("r3-density-1e30", ["fill", "builtin:sphere", "--resolution", "16", "--density", "1e30"],
     {}, FAIL, "from density 1e+30", None),
    ("r3-count-huge", ["fill", "builtin:sphere", "--resolution", "16", "-n", "99999999999"],
     {}, FAIL, "the largest is", None),
    ("r3-part-recipes-empty", ["fill", "builtin:sphere", "--part-recipes", ""], {}, FAIL,
     "--part-recipes", None),
    ("r3-part-recipes-empty-entry", ["fill", "builtin:sphere", "--part-recipes", "a.toml,,"],
     {"a.toml": RECIPE.encode()}, FAIL, "no empty entry", None),
    ("r3-batch-radius-negative", ["batch", "j.toml", "-o", "OUT"],
     {"j.toml": b"[[job]]\nshape = 'builtin:sphere'\nradius = -1\n"}, FAIL,
     "j.toml:1: job 'job': fiber radius is -1.0", None),
    ("r3-batch-length-zero", ["batch", "j.toml", "-o", "OUT"],
     {"j.toml": b"[defaults]\nlength = 0\n[[job]]\nshape = 'builtin:sphere'\n"}, FAIL,
     "length is 0.0", None),
    # Messages that name the real cause.
    ("r3-render-target-1e30", ["render", "a.npz", "-o", "r.png", "--width", "16", "--height",
                               "16", "--samples", "1", "--target", "1e30", "1e30", "1e30"],
     {"a.npz": NPZ}, FAIL, "camera target is [1e+30", None),
    ("r3-obj-face-index", ["fill", "b.obj", *SMALL],
     {"b.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 1000000000\n"}, FAIL, "names a vertex",
     None),
    ("r3-tiny-mesh-scale-to", ["fill", "t.obj", *SMALL, "--scale-to", "50"],
     {"t.obj": _tet(scale=1.7e-9)}, FAIL, "rescale it in the file", None),
    ("r3-cache-info-old-dotfile", ["cache", "info"], {}, {0}, None, "cachefile:.profile"),
    ("r3-cache-clear-old-dotfile", ["cache", "clear"], {}, FAIL, "does not look like",
     "cachefile:.profile"),
]  # fmt: skip


def _csv(text):
    return {"t.csv": text.encode()}


def _field(vectors, bounds=True):
    out = {"f.npy": _npy(np.asarray(vectors, float))}
    if bounds:
        out["f.json"] = b'{"bounds": [[-30, -30, -30], [30, 30, 30]]}'
    return out


ONES = np.ones((4, 4, 4, 3))
#: Round 4 (issue 25's follow-up): the options added since round 3 (--flex, --settle,
#: --orientation, size distributions) and what round 3 left (a cache path that is a file).
#: One line a case: id, argv, files, exit codes, the message's phrase, special.
ROUND4 = [
    ("r4-flex-0", ["fill", *SMALL, "--flex", "0"], {}, FAIL, "finite number > 0", None),
    ("r4-flex-negative", ["fill", *SMALL, "--flex", "-1"], {}, FAIL, "> 0", None),
    ("r4-flex-nan", ["fill", *SMALL, "--flex", "nan"], {}, FAIL, "not a finite number", None),
    ("r4-flex-inf", ["fill", *SMALL, "--flex", "inf"], {}, FAIL, "not a finite number", None),
    ("r4-flex-1e400", ["fill", *SMALL, "--flex", "1e400"], {}, FAIL, "finite", None),
    ("r4-flex-text", ["fill", *SMALL, "--flex", "abc"], {}, FAIL, "not a number", None),
    ("r4-settle-letter", ["fill", *SMALL, "--settle", "q"], {}, FAIL, "unit vector", None),
    ("r4-settle-zero", ["fill", *SMALL, "--settle", "0,0,0"], {}, FAIL, "unit vector", None),
    ("r4-settle-two", ["fill", *SMALL, "--settle", "1,1"], {}, FAIL, "unit vector", None),
    ("r4-settle-nan", ["fill", *SMALL, "--settle", "nan,0,0"], {}, FAIL, "unit vector", None),
    ("r4-settle-not-unit", ["fill", *SMALL, "--settle", "1,2,3"], {}, FAIL, "unit vector",
     None),
    ("r4-settle-too-many", ["fill", "builtin:sphere", "--resolution", "16", "-n", "100000",
                            "--settle"], {}, FAIL, "holds about", None),
    ("r4-orientation-unknown", ["fill", *SMALL, "--orientation", "bogus"], {}, FAIL,
     "is unknown", None),
    ("r4-orientation-axis", ["fill", *SMALL, "--orientation", "axis:q"], {}, FAIL,
     "axis 'q'", None),
    ("r4-orientation-spread", ["fill", *SMALL, "--orientation", "axis:z:1000"], {}, FAIL,
     "[0, 90]", None),
    ("r4-orientation-beta-0", ["fill", *SMALL, "--orientation", "beta:0"], {}, FAIL, "> 0",
     None),
    ("r4-orientation-beta-nan", ["fill", *SMALL, "--orientation", "beta:nan"], {}, FAIL,
     "finite", None),
    ("r4-orientation-trace", ["fill", *SMALL, "--orientation", "tensor:1,1,1"], {}, FAIL,
     "trace", None),
    ("r4-orientation-not-psd", ["fill", *SMALL, "--orientation", "tensor:1,0,0,5,5,5"], {},
     FAIL, "semi-definite", None),
    ("r4-orientation-field-missing", ["fill", *SMALL, "--orientation", "field:f.npy"], {},
     FAIL, "does not exist", None),
    ("r4-orientation-field-no-bounds", ["fill", *SMALL, "--orientation", "field:f.npy"],
     _field(ONES, bounds=False), FAIL, "beside it", None),
    ("r4-orientation-field-nan", ["fill", *SMALL, "--orientation", "field:f.npy"],
     _field(np.full((4, 4, 4, 3), np.nan)), FAIL, "nan or infinite", None),
    ("r4-orientation-field-zero", ["fill", *SMALL, "--orientation", "field:f.npy"],
     _field(np.zeros((4, 4, 4, 3))), FAIL, "zero vectors", None),
    ("r4-orientation-field-fifo", ["fill", *SMALL, "--orientation", "field:f.npy"], {},
     FAIL, "f.npy", "fifo:f.npy"),
    ("r4-length-lognormal-0", ["fill", *SMALL, "--length", "lognormal:0:1"], {}, FAIL,
     "must be > 0", None),
    ("r4-length-sigma", ["fill", *SMALL, "--length", "lognormal:5:100"], {}, FAIL, "[0, 10]",
     None),
    ("r4-length-normal-sd", ["fill", *SMALL, "--length", "normal:5:-1"], {}, FAIL, "SD", None),
    ("r4-length-uniform-order", ["fill", *SMALL, "--length", "uniform:5:1"], {}, FAIL,
     "0 < min <= max", None),
    ("r4-length-huge", ["fill", *SMALL, "--length", "lognormal:1e300:1"], {}, FAIL,
     "grid would have", None),
    ("r4-radius-nan-median", ["fill", *SMALL, "--radius", "lognormal:nan:1"], {}, FAIL,
     "median is nan", None),
    ("r4-radius-nan-sd", ["fill", *SMALL, "--radius", "normal:1:nan"], {}, FAIL, "SD is nan",
     None),
    ("r4-table-missing", ["fill", *SMALL, "--length", "table:t.csv"], {}, FAIL,
     "does not exist", None),
    ("r4-table-empty", ["fill", *SMALL, "--length", "table:t.csv"], _csv(""), FAIL, "no rows",
     None),
    ("r4-table-text", ["fill", *SMALL, "--length", "table:t.csv"], _csv("a,b\n"), FAIL,
     "no rows", None),
    ("r4-table-negative-weight", ["fill", *SMALL, "--length", "table:t.csv"],
     _csv("1,-1\n2,1\n"), FAIL, "weights finite and >= 0", None),
    ("r4-table-zero-weights", ["fill", *SMALL, "--length", "table:t.csv"], _csv("1,0\n2,0\n"),
     FAIL, "all 0", None),
    ("r4-table-nan", ["fill", *SMALL, "--length", "table:t.csv"], _csv("5,1\nnan,1\n"), FAIL,
     "row 2", None),
    ("r4-table-big", ["fill", *SMALL, "--length", "table:t.csv"], _csv("1,1\n" * 300_000),
     FAIL, "the limit is", None),
    ("r4-table-zero-link", ["fill", *SMALL, "--length", "table:t.csv"], {}, FAIL, "t.csv",
     "devzero:t.csv"),
    # A batch job on a mesh through the grid cap and the mesh's own checks, at expansion.
    ("r4-batch-unscaled-mesh", ["batch", "j.toml", "-o", "OUT"],
     {"j.toml": b"[[job]]\nshape = 't.obj'\ncount = 4\n", "t.obj": _tet()}, FAIL,
     "j.toml:1: job 'job': the signed distance grid would have", None),
    ("r4-batch-missing-mesh", ["batch", "j.toml", "-o", "OUT"],
     {"j.toml": b"[[job]]\nshape = 'gone.obj'\n"}, FAIL, "does not exist", None),
    ("r4-batch-broken-mesh", ["batch", "j.toml", "-o", "OUT"],
     {"j.toml": b"[[job]]\nshape = 'b.obj'\n", "b.obj": b"v 0 0 0\nf 1 2 3\n"}, FAIL,
     "j.toml:1:", None),
    # A cache path that is a file: one warning line, the fill done, nothing cached.
    ("r4-cache-is-a-file", ["fill", *SMALL, "-o", "x.npz"], {}, {0}, None, "cacheisfile"),
    ("r4-cache-info-on-a-file", ["cache", "info"], {}, FAIL, "is not a folder", "cacheisfile"),
    ("r4-cache-clear-on-a-file", ["cache", "clear"], {}, FAIL, "is not a folder",
     "cacheisfile"),
]  # fmt: skip


def table_cases(rng: random.Random) -> list[Case]:
    del rng
    return [Case(i, argv, dict(files), set(expect), special, says)
            for i, argv, files, expect, says, special in ROUND3 + ROUND4]  # fmt: skip


def all_cases() -> list[Case]:
    rng = random.Random(11)
    return (mesh_cases(rng) + argv_cases(rng) + recipe_cases(rng) + npz_cases(rng)
            + hair_cases(rng) + output_cases(rng) + cache_cases(rng)
            + table_cases(rng))  # fmt: skip


CASES = all_cases()


# --------------------------------------------------------------------------- harness


def _snapshot(folder: Path) -> dict[str, bytes]:
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_symlink() or not p.is_file():
            continue
        out[str(p.relative_to(folder))] = p.read_bytes()
    return out


def _temporaries(folder: Path) -> list[str]:
    if not folder.is_dir():
        return []
    return [str(p) for p in folder.rglob("*") if ".tmp-" in p.name]


def _big_npz() -> bytes:
    # A fiber of 70000 vertices: valid as npz, over HAIR's 65536 per strand.
    buf = io.BytesIO()
    pts = np.zeros((70000, 3))
    pts[:, 0] = np.arange(70000) * 1e-3
    np.savez(buf, format_version=np.array(1), points=pts, counts=np.array([70000]),
             radii=np.array([0.05]), lengths=np.array([70.0]), params=np.array("{}"),
             measures=np.array("{}"))  # fmt: skip
    return buf.getvalue()


def _prepare(case: Case, folder: Path, cache: Path) -> None:
    for name, data in case.files.items():
        if data is not None:
            (folder / name).parent.mkdir(parents=True, exist_ok=True)
            (folder / name).write_bytes(data)
    if not case.special:
        return
    kind, _, arg = case.special.partition(":")
    if kind == "dir":
        (folder / arg).mkdir()
    elif kind == "fifo":
        os.mkfifo(folder / arg)
    elif kind == "devnull":
        os.symlink("/dev/null", folder / arg)
    elif kind == "devzero":
        os.symlink("/dev/zero", folder / arg)
    elif kind == "hardlink":
        a, b = arg.split(":")
        os.link(folder / a, folder / b)
    elif kind == "symlink":
        a, b = arg.split(":")
        os.symlink(a, folder / b)
    elif kind == "cachefile":  # a user's file, two days old, in the cache folder
        cache.mkdir(parents=True, exist_ok=True)
        (cache / arg).write_bytes(b"MeshVersionFormatted 2\n")
        os.utime(cache / arg, (1e9, 1e9))
    elif kind == "bignpz":
        (folder / arg).write_bytes(_big_npz())
    elif kind == "staletemp":
        cache.mkdir(parents=True, exist_ok=True)
        dead = _dead_pid()
        (cache / f".{'ab' * 32}.tmp-{dead}-x{arg}.sdfgrid").write_bytes(b"\0" * 4096)
        (cache / f"{'cd' * 32}.sdfgrid").write_bytes(b"FFSDF1\n")  # one counted entry
    elif kind == "badcache":
        _plant_bad_cache(folder, cache, arg)
    elif kind == "cacheisfile":
        cache.write_bytes(b"not a folder")


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _plant_bad_cache(folder: Path, cache: Path, kind: str) -> None:
    """Fill once to make the mesh's cache entry, then rewrite its header (checksum valid)."""
    import contextlib

    with contextlib.redirect_stdout(io.StringIO()):
        assert cli.main(["fill", str(folder / "s.obj"), *SMALL, "-q"]) == 0
    (entry,) = cache.glob("*.sdfgrid")
    if kind in ("devzero", "fifo"):  # the entry replaced by a link to /dev/zero, a FIFO
        entry.unlink()
        os.symlink("/dev/zero", entry) if kind == "devzero" else os.mkfifo(entry)
        return
    blob = entry.read_bytes()
    (n,) = struct.unpack_from("<Q", blob, 7)
    head = json.loads(blob[15 : 15 + n])
    payload = blob[15 + n :]
    bad = {"list": [1, 2], "meta-list": head | {"meta": [1]}, "shape-text": head | {"shape": "x"},
           "origin-text": head | {"origin": "x"}, "h-null": head | {"h": None},
           "sha-number": head | {"payload_sha256": 5}, "dtype-list": head | {"dtype": [1]},
           "random": None}[kind]  # fmt: skip
    hb = json.dumps(bad).encode() if bad is not None else os.urandom(64)
    entry.write_bytes(b"FFSDF1\n" + struct.pack("<Q", len(hb)) + hb + payload)


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("FIBERFILL_CACHE_DIR", str(cache))
    return cache


def run_case(case: Case, folder: Path, capsys) -> tuple[int, str, str]:
    """``cli.main`` in-process; a Python warning counts as the stderr lines it would print."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            code = cli.main(case.argv)
        except SystemExit as exc:  # argparse's usage errors
            code = exc.code
    out, err = capsys.readouterr()
    shown = [w for w in caught if not issubclass(w.category, DeprecationWarning)]
    err += "".join(f"{w.filename}:{w.lineno}: {w.category.__name__}: {w.message}\n" for w in shown)
    return code, out, err


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_fuzz_case(case, tmp_path, cache_dir, capsys, monkeypatch):
    folder = tmp_path / "work"
    folder.mkdir()
    _prepare(case, folder, cache_dir)
    capsys.readouterr()
    monkeypatch.chdir(folder)
    before = _snapshot(folder)
    code, out, err = run_case(case, folder, capsys)
    lines = err.strip().splitlines()
    assert code in case.expect, f"exit {code}, expected {case.expect}: {err}"
    assert "Traceback" not in err and "Traceback" not in out
    assert len(lines) <= 1, err
    if code != 0:
        assert len(lines) == 1 and lines[0].startswith("fiberfill"), err
        if case.says:
            assert case.says.lower() in lines[0].lower(), lines[0]
    assert _temporaries(folder) == [] and _temporaries(cache_dir) == []
    after = _snapshot(folder)
    if code != 0:
        assert after == before  # nothing new, nothing changed
    else:
        named = [case.argv[i + 1] for i, a in enumerate(case.argv[:-1]) if a == "-o"]
        outputs = case.outputs or tuple(named)
        for name in outputs:
            assert name in after and after[name] != b"old", name
        unchanged = {k: v for k, v in after.items() if k not in outputs}
        assert unchanged == {k: v for k, v in before.items() if k not in outputs}
    if case.special and case.special.startswith("cachefile:"):
        user = cache_dir / case.special.partition(":")[2]
        assert user.read_bytes() == b"MeshVersionFormatted 2\n"
    if case.special and case.special.startswith("staletemp"):
        assert "1 cached grids" in out and "removed 1 stale" in out
        assert not any(p.name.startswith(".") for p in cache_dir.iterdir())


def test_there_are_enough_cases():
    assert len(CASES) >= 300
    assert len({c.id for c in CASES}) == len(CASES)


def test_a_consistent_zip_bomb_is_refused_by_memory(tmp_path, monkeypatch):
    """Sizes that agree with each other but not with the memory at hand: refused unread."""
    from fiberfill.io import npz

    path = tmp_path / "a.npz"
    path.write_bytes(NPZ)
    monkeypatch.setattr(npz, "available_memory", lambda: 1000)
    with pytest.raises(ff.FiberfillError, match="GiB to read"):
        ff.read(path)


# --------------------------------------------------------------------------- subprocesses


def _cli(args, cwd, env=None, timeout=120):
    full = os.environ | {"PYTHONUNBUFFERED": "1"} | (env or {})
    return subprocess.run([sys.executable, "-m", "fiberfill.cli", *args], cwd=cwd,
                          capture_output=True, text=True, env=full, timeout=timeout)  # fmt: skip


@pytest.mark.parametrize(
    "env, args, says",
    [
        ({"FIBERFILL_THREADS": "0"}, ["fill", *SMALL], "FIBERFILL_THREADS"),
        ({"FIBERFILL_THREADS": "abc"}, ["fill", *SMALL], "FIBERFILL_THREADS"),
        ({"FIBERFILL_THREADS": "100000"}, ["fill", *SMALL], "FIBERFILL_THREADS"),
        ({}, ["fill", *SMALL, "--threads", "100000"], "threads"),
        ({}, ["fill", "big.obj", *SMALL], "coordinates"),  # segfaulted in igl before
        ({}, ["fill", "m.obj", *SMALL, "--scale-to", "1e100"], "--scale-to"),
        ({}, ["fill", *SMALL, "--seed", "-5"], "--seed"),
    ],
    ids=[
        "threads-0",
        "threads-abc",
        "threads-1e5",
        "threads-flag-1e5",
        "coords-1e306",
        "scale-1e100",
        "seed-neg",
    ],
)
def test_fuzz_subprocess(tmp_path, env, args, says):
    (tmp_path / "big.obj").write_bytes(_tet(1e306))
    (tmp_path / "m.obj").write_bytes(MESH[".obj"])
    before = _snapshot(tmp_path)
    run = _cli(args, tmp_path, env)
    assert run.returncode == 2, run.stderr
    assert len(run.stderr.strip().splitlines()) == 1 and says in run.stderr, run.stderr
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize("args", [["fill", *SMALL, "-o", "a.npz", "-o", "a.obj"],
                                  ["fill", *SMALL, "-o", "a.npz", "--json"],
                                  ["convert", "in.npz", "a.npz", "a.obj"]],
                         ids=["fill", "fill-json", "convert"])  # fmt: skip
def test_a_full_standard_output_replaces_no_output(tmp_path, args):
    """``> /dev/full``: the report cannot be written, so the command fails in one line and
    every old output stays (the report is flushed before the outputs are renamed)."""
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full on this system")
    (tmp_path / "in.npz").write_bytes(NPZ)
    for name in ("a.npz", "a.obj"):
        (tmp_path / name).write_bytes(b"old")
    before = _snapshot(tmp_path)
    with open("/dev/full", "w") as full:
        run = subprocess.run([sys.executable, "-m", "fiberfill.cli", *args], cwd=tmp_path,
                             stdout=full, stderr=subprocess.PIPE, text=True)  # fmt: skip
    assert run.returncode == 2, run.stderr
    assert run.stderr.strip() == ("fiberfill: error: cannot write to standard output (No space "
                                  "left on device); no output file was replaced")  # fmt: skip
    assert _snapshot(tmp_path) == before and _temporaries(tmp_path) == []


def test_a_reader_that_leaves_costs_no_output(tmp_path):
    """``| head -0``, a reader gone before the report: it goes nowhere, the outputs are
    written all the same, exit 0."""
    (tmp_path / "a.npz").write_bytes(b"old")
    proc = subprocess.Popen([sys.executable, "-m", "fiberfill.cli", "fill", *SMALL, "-o",
                             "a.npz"], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)  # fmt: skip
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 0, err
    assert err == b"" and ff.read(tmp_path / "a.npz").n_fibers == 4


def test_unicode_output_name_on_an_ascii_terminal(tmp_path):
    run = _cli(["fill", *SMALL, "-o", "fïbers-ü.npz"], tmp_path, {"PYTHONIOENCODING": "ascii"})
    assert run.returncode == 0, run.stderr
    assert "wrote f\\xefbers-\\xfc.npz" in run.stdout
    assert (tmp_path / "fïbers-ü.npz").stat().st_size > 0
    assert _temporaries(tmp_path) == []


def test_disk_full_is_one_line_for_every_format(tmp_path, capsys, monkeypatch):
    """A file size limit (RLIMIT_FSIZE, in-process) stands in for a full disk: every
    writer fails with one line naming the output, and the earlier outputs survive."""
    import resource
    import signal

    src = tmp_path / "a.npz"
    src.write_bytes(_npz_with())
    small = ff.read(src)
    big = ff.Aggregate(np.tile(small.points, (40, 1)), np.tile(small.counts, 40),
                       np.tile(small.radii, 40), np.tile(small.lengths, 40))  # fmt: skip
    ff.write(big, src)
    outs = ["o.npz", "o.obj", "o.ply", "o.hair", "o.pbrt", "o.glb", "o.gltf", "o.usda", "o.xml"]
    for o in outs:
        (tmp_path / o).write_bytes(b"old")
    monkeypatch.chdir(tmp_path)
    limit = resource.getrlimit(resource.RLIMIT_FSIZE)
    previous = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    codes = {}
    try:
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, limit[1]))
        for o in outs:
            codes[o] = cli.main(["convert", "a.npz", o]), capsys.readouterr().err
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, limit)
        signal.signal(signal.SIGXFSZ, previous)
    for o, (code, err) in codes.items():
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and "cannot write 'o" in lines[0], (o, err)
    assert all((tmp_path / o).read_bytes() == b"old" for o in outs)
    assert _temporaries(tmp_path) == []


@pytest.mark.parametrize(
    "argv",
    [
        ["fill", "builtin:sphere", "-n", "200000", "--tubes", "--tube-sides", "64", "-o", "t.obj"],
        ["fill", "builtin:sphere", "--vertices", "4000", "--tubes", "-o", "t.ply"],
        ["convert", "a.npz", "t.obj", "--tubes", "--tube-sides", "64"],
    ],
    ids=["fill-count", "fill-default-count", "convert"],
)
def test_a_tube_mesh_over_the_memory_is_refused_up_front(argv, tmp_path, capsys, monkeypatch):
    """Issue 25, item 7: fibers x vertices x tube sides against the memory available, one
    line, before the fill (and, for convert, before the mesh is built)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a.npz").write_bytes(NPZ)
    have = 1 << 30 if argv[0] == "fill" else 1 << 10
    monkeypatch.setattr(ff._util, "available_memory", lambda: have)
    monkeypatch.setattr(ff.pipeline, "fill", lambda *a, **k: pytest.fail("filled"))
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tube sides" in err[0] and "GiB of memory" in err[0], err
    assert not (tmp_path / "t.obj").exists() and not (tmp_path / "t.ply").exists()


def test_out_of_memory_names_the_stage(tmp_path):
    """With 400 MB of address space beyond what the imports take, the grid of --resolution
    500 (under the node cap) cannot be built: the message names the grid and what to
    change, not the fiber count."""
    script = (
        "import resource, sys\n"
        "from fiberfill.cli import main\n"
        "import fiberfill.pipeline\n"
        "size = next(int(ln.split()[1]) for ln in open('/proc/self/status')\n"
        "            if ln.startswith('VmSize:')) << 10\n"
        "resource.setrlimit(resource.RLIMIT_AS, (size + (400 << 20), resource.RLIM_INFINITY))\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    args = ["fill", "builtin:sphere", "-n", "20", "--resolution", "500", "-o", "x.npz"]
    run = subprocess.run([sys.executable, "-c", script, *args], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "signed distance grid" in lines[0] and "--resolution" in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_out_of_memory_in_stats_names_stats_options(tmp_path, capsys, monkeypatch):
    """Issue 25: stats ran out of memory naming fill's --resolution and -n x --vertices."""
    from fiberfill.beyond import stats as stats_module

    def exhausted(*a, **k):
        raise MemoryError

    (tmp_path / "a.npz").write_bytes(NPZ)
    monkeypatch.setattr(stats_module, "stats", exhausted)
    assert cli.main(["stats", str(tmp_path / "a.npz")]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "--cells" in line and "--probes" in line, line
    assert "--resolution" not in line and "--vertices" not in line, line


def test_the_unscaled_spot_is_refused_before_any_grid(tmp_path, capsys, monkeypatch):
    """Issue 11, item 7: spot.obj is 1.7 units across; 10-unit fibers made a 16 GB grid."""
    from conftest import mesh_path

    spot = mesh_path("spot.obj")
    monkeypatch.chdir(tmp_path)
    assert cli.main(["fill", str(spot), "-o", "x.npz"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "grid would have" in err[0] and "--scale-to" in err[0]
    assert list(tmp_path.iterdir()) == []
