"""Import fiberfill's USD and OBJ outputs into Blender and print what Blender sees.

Runs with the ``bpy`` package (Blender as a Python module) in a virtual environment of its
own: bpy 5.0 is built for Python 3.11 and needs numpy < 2, which fiberfill's own
environment does not pin. Not part of ``make test``.

Setup and use::

    python3.11 -m venv /tmp/bpyenv
    /tmp/bpyenv/bin/pip install bpy 'numpy<2'
    .venv/bin/fiberfill fill builtin:sphere -n 256 --seed 1 -o fibers.usdc -o fibers.obj
    /tmp/bpyenv/bin/python scripts/blender_import.py fibers.usdc fibers.obj --fibers 256 \\
        --vertices 8192

For each file it prints one line per imported object: its type and, for hair curves
(``CURVES``), the curve and point counts and the radius range; for a legacy ``CURVE``, the
splines and points; for a ``MESH`` (OBJ ``l`` elements become loose edges), vertices,
edges, faces and the number of polylines (connected runs of edges). With ``--fibers`` and
``--vertices`` it checks the counts and exits 1 on a mismatch.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _components(n_vertices: int, edges) -> int:
    """Connected components of the edge graph that hold at least one edge."""
    parent = list(range(n_vertices))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    used = set()
    for a, b in edges:
        used.add(a)
        used.add(b)
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[ra] = rb
    return len({find(v) for v in used})


def inspect(path: Path) -> list[dict]:
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    suffix = path.suffix.lower()
    if suffix in (".usd", ".usda", ".usdc"):
        result = bpy.ops.wm.usd_import(filepath=str(path))
    elif suffix == ".obj":
        result = bpy.ops.wm.obj_import(filepath=str(path))
    else:
        raise SystemExit(f"blender_import: {path} is neither USD nor OBJ")
    if "FINISHED" not in result:
        raise SystemExit(f"blender_import: Blender could not import {path}: {result}")
    found = []
    for obj in bpy.context.scene.objects:
        info = {"file": path.name, "object": obj.name, "type": obj.type}
        data = obj.data
        if obj.type == "CURVES":
            info["curves"] = len(data.curves)
            info["points"] = len(data.points)
            radius = data.attributes.get("radius")
            if radius is not None and len(radius.data):
                values = [r.value for r in radius.data]
                info["radius"] = (min(values), max(values))
        elif obj.type == "CURVE":
            info["curves"] = len(data.splines)
            info["points"] = sum(len(s.points) + len(s.bezier_points) for s in data.splines)
        elif obj.type == "MESH":
            edges = [tuple(e.vertices) for e in data.edges]
            info.update(
                vertices=len(data.vertices),
                edges=len(edges),
                faces=len(data.polygons),
                curves=_components(len(data.vertices), edges),
                points=len(data.vertices),
            )
        found.append(info)
    return found


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", type=Path, help=".usd/.usda/.usdc or .obj files")
    parser.add_argument("--fibers", type=int, help="expected number of curves")
    parser.add_argument("--vertices", type=int, help="expected number of points")
    args = parser.parse_args(argv)
    import bpy

    print(f"Blender {bpy.app.version_string}")
    ok = True
    for path in args.files:
        if not path.is_file():
            raise SystemExit(f"blender_import: {path} does not exist")
        objects = inspect(path.resolve())
        fibers = [o for o in objects if o["type"] in ("CURVES", "CURVE") or o.get("faces") == 0]
        for o in objects:
            print("  " + ", ".join(f"{k}={v}" for k, v in o.items()))
        curves = sum(o.get("curves", 0) for o in fibers)
        points = sum(o.get("points", 0) for o in fibers)
        print(f"{path.name}: Blender sees {curves} curves, {points} points")
        if args.fibers is not None and curves != args.fibers:
            print(f"  MISMATCH: expected {args.fibers} curves")
            ok = False
        if args.vertices is not None and points != args.vertices:
            print(f"  MISMATCH: expected {args.vertices} points")
            ok = False
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
