"""Runs inside Blender (the bpy venv's python) for tests/test_blender.py; writes JSON facts.

Usage: python blender_checks.py EXTENSION.zip MESH_FILE ALEMBIC_FILE OUT.json

Installs the extension zip through Blender's extensions API (``package_install_files``)
unless the same zip is installed already (its SHA-256 is kept beside the install, so a
rerun keeps numba's compiled kernels), enables it, runs ``object.fiberfill_fill`` on a
moved and stretched cube with a modifier, on Suzanne with a recipe and on a real mesh,
calls ``fiberfill.blender.fill_object``, provokes errors, imports an Alembic file, and
records what Blender holds. The assertions are in tests/test_blender.py.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
import traceback
from pathlib import Path

import bpy
import numpy as np

EXT = "bl_ext.user_default.fiberfill"


def install(zip_path: Path) -> dict:
    digest = hashlib.sha256(zip_path.read_bytes()).hexdigest()
    stamp = Path(bpy.utils.user_resource("EXTENSIONS")) / "fiberfill-test-installed.sha256"
    t = time.perf_counter()
    if stamp.is_file() and stamp.read_text() == digest and EXT in _addon_modules():
        result = ["REUSED"]
    elif stamp.is_file() and stamp.read_text() == digest:
        result = ["ENABLED"]
        bpy.ops.preferences.addon_enable(module=EXT)
    else:
        result = bpy.ops.extensions.package_install_files(
            filepath=str(zip_path), repo="user_default", enable_on_install=True
        )
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
        result = sorted(result)
    bpy.ops.wm.save_userpref()
    return {
        "result": result,
        "seconds": time.perf_counter() - t,
        "enabled": EXT in _addon_modules(),
    }


def _addon_modules():
    return list(bpy.context.preferences.addons.keys())


def curves_facts(obj) -> dict:
    data = obj.data
    n_points = len(data.points)
    pts = np.empty(3 * n_points, np.float32)
    data.position_data.foreach_get("vector", pts)
    radius = np.empty(n_points, np.float32)
    data.attributes["radius"].data.foreach_get("value", radius)
    sizes = np.array([c.points_length for c in data.curves])
    facts = {
        "name": obj.name,
        "type": obj.type,
        "curves": len(data.curves),
        "points": n_points,
        "sizes": sorted(set(sizes.tolist())),
        "radius": [float(radius.min()), float(radius.max())],
        "lo": pts.reshape(-1, 3).min(axis=0).tolist(),
        "hi": pts.reshape(-1, 3).max(axis=0).tolist(),
        "fibers_property": obj.get("fiberfill_fibers"),
        "identity": [list(r) for r in obj.matrix_world] == [list(r) for r in np.eye(4)],
    }
    from fiberfill.blender.objects import COLOR_ATTRIBUTE

    color = data.attributes.get(COLOR_ATTRIBUTE)
    if color is not None:
        rgba = np.empty(4 * len(color.data), np.float32)
        color.data.foreach_get("color", rgba)
        facts["color_domain"] = color.domain
        facts["colors"] = sorted({tuple(np.round(c[:3], 4).tolist()) for c in rgba.reshape(-1, 4)})
    if data.materials:
        mat = data.materials[0]
        facts["material"] = mat.name
        facts["material_nodes"] = sorted(n.bl_idname for n in mat.node_tree.nodes)
        hair = [n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfHairPrincipled"]
        facts["hair_color_linked"] = bool(hair and hair[0].inputs["Color"].is_linked)
    facts["_points"] = pts.reshape(-1, 3)
    return facts


def inside(points: np.ndarray, obj) -> dict:
    """Where ``points`` lie against ``obj``'s evaluated world-space mesh.

    ``share``: the share with winding number above 1/2 (inside); ``worst``: the largest
    exact signed distance (> 0 outside), over the mesh's largest side.
    """
    import igl  # bundled with the extension

    import fiberfill.blender as fb

    shape = fb.mesh_shape(obj)
    p = points.astype(np.float64)
    w = igl.fast_winding_number(shape.vertices, shape.faces, p)
    side = float((shape.bounds[1] - shape.bounds[0]).max())
    return {"share": float(np.mean(w > 0.5)), "worst": float(shape.sdf(p).max()) / side}


def run_fill(obj, **settings) -> dict:
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    for key, value in settings.items():
        setattr(obj.fiberfill, key, value)
    t = time.perf_counter()
    try:
        result = sorted(bpy.ops.object.fiberfill_fill())
        error = None
    except RuntimeError as exc:  # an operator's ERROR report reaches a script as this
        result, error = ["ERROR"], str(exc)
    return {"result": result, "error": error, "seconds": time.perf_counter() - t}


def fibers_of(obj):
    return [o for o in bpy.data.objects if o.get("fiberfill_source") == obj.name]


def main(zip_path, mesh_path, abc_path, out_path):
    facts = {}
    # The factory scene but the user's preferences, where the extension stays enabled (saved
    # below): resetting them would disable it, and Blender would remove its wheels.
    bpy.ops.wm.read_homefile(use_factory_startup=True)
    facts["install"] = install(Path(zip_path))
    import fiberfill
    import fiberfill.blender as fb

    facts["numpy"] = np.__version__
    facts["fiberfill_file"] = fiberfill.__file__
    facts["registered"] = {
        "operator": hasattr(bpy.ops.object, "fiberfill_fill")
        and bpy.ops.object.fiberfill_fill.get_rna_type().name == "Fill with Fibers",
        "panel": hasattr(bpy.types, "VIEW3D_PT_fiberfill")
        and bpy.types.VIEW3D_PT_fiberfill.bl_category == "Fiberfill",
        "menu": any(
            getattr(f, "__module__", "").startswith("fiberfill.blender")
            for f in bpy.types.VIEW3D_MT_object._dyn_ui_initialize()
        ),
    }

    # A cube moved, stretched, with a modifier: the evaluated mesh in world space.
    cube = bpy.data.objects["Cube"]
    cube.location = (5.0, 0.0, 0.0)
    cube.scale = (1.0, 1.0, 2.0)
    cube.modifiers.new("bevel", "BEVEL").width = 0.2
    run = run_fill(cube, count=200, vertices=16, resolution=40, seed=1)
    fibers = fibers_of(cube)
    facts["cube"] = {"run": run, "objects": len(fibers)}
    if fibers:
        f = curves_facts(fibers[0])
        facts["cube"].update({k: v for k, v in f.items() if k != "_points"})
        facts["cube"]["inside"] = inside(f["_points"], cube)
        # The second run, other settings: the same object, refilled.
        first = fibers[0].as_pointer()
        n_objects = len(bpy.data.objects)
        run2 = run_fill(cube, count=120, seed=2)
        again = fibers_of(cube)
        facts["cube"]["second"] = {
            "run": run2,
            "objects": len(again),
            "same_object": bool(again) and again[0].as_pointer() == first,
            "scene_objects_added": len(bpy.data.objects) - n_objects,
            "curves": len(again[0].data.curves) if again else None,
        }
        # Live: a changed setting refills at once (small fills), a large one says so.
        before = curves_facts(again[0])["_points"].copy()
        cube.fiberfill.live = True
        cube.fiberfill.seed = 7
        live = fibers_of(cube)[0]
        after = curves_facts(live)["_points"]
        cube.fiberfill.count = 100000
        facts["cube"]["live"] = {
            "same_object": live.as_pointer() == first,
            "curves": len(live.data.curves),
            "moved": bool(before.shape != after.shape or not np.allclose(before, after)),
            "large_status": cube.fiberfill.status,
            "large_curves": len(fibers_of(cube)[0].data.curves),
        }
        cube.fiberfill.live = False
        cube.fiberfill.count = 120

    # Suzanne: three separate parts and open eye holes; a recipe's colours.
    bpy.ops.mesh.primitive_monkey_add(location=(0.0, 0.0, 0.0))
    monkey = bpy.context.active_object
    run = run_fill(monkey, count=300, recipe="house-dust", resolution=64, seed=3)
    fibers = fibers_of(monkey)
    facts["suzanne"] = {"run": run, "objects": len(fibers)}
    if fibers:
        f = curves_facts(fibers[0])
        facts["suzanne"].update({k: v for k, v in f.items() if k != "_points"})
        facts["suzanne"]["inside"] = inside(f["_points"], monkey)
        facts["suzanne"]["parts"] = len(monkey.data.polygons) and _parts(monkey)
        facts["recipe_colors"] = sorted(
            tuple(np.round(np.array(k.color, np.float32), 4).tolist())
            for k in fiberfill.load_recipe("house-dust").kinds
            if k.color is not None
        )

    # A real mesh from ../shared/meshes, through fill_object (the scripting entry point).
    bpy.ops.wm.obj_import(filepath=mesh_path)
    mesh = bpy.context.selected_objects[0]
    t = time.perf_counter()
    obj = fb.fill_object(mesh, count=150, vertices=12, resolution=48, seed=4,
                         orientation="axis:z:20", flex=1.0)  # fmt: skip
    facts["mesh"] = {"seconds": time.perf_counter() - t, "objects": len(fibers_of(mesh))}
    f = curves_facts(obj)
    facts["mesh"].update({k: v for k, v in f.items() if k != "_points"})
    facts["mesh"]["inside"] = inside(f["_points"], mesh)
    facts["mesh"]["side"] = float(max(mesh.dimensions))
    # The same fill through the API, from the same evaluated mesh: the same fibers (as the
    # float32 positions Blender's curves keep).
    shape = fb.mesh_shape(mesh)
    kwargs = fb.fill_arguments(shape.bounds, count=150, vertices=12, resolution=48, seed=4,
                               orientation="axis:z:20", flex=1.0)  # fmt: skip
    api = fiberfill.fill(shape, **kwargs)
    facts["mesh"]["same_as_api"] = bool(
        np.array_equal(np.asarray(api.points, np.float32), np.asarray(f["_points"], np.float32))
    )

    # The UI thread while a fill works in its worker thread (job.FillJob, as the modal
    # operator runs it): the main thread ticks every 5 ms; a kernel that held the GIL would
    # stall it for the kernel's whole run. Then a cancelled fill, as Esc does it.
    facts["ui"] = ui_ticks(mesh)

    # Errors: a non-mesh object, a flat mesh, impossible settings.
    errors = {}
    camera = bpy.data.objects["Camera"]
    errors["camera"] = run_fill(camera)
    bpy.ops.mesh.primitive_plane_add()
    errors["plane"] = run_fill(bpy.context.active_object)
    errors["fraction"] = run_fill(cube, count_mode="FRACTION", fill_fraction=1.0)
    facts["errors"] = errors

    # Blender's Alembic importer on a file fiberfill wrote.
    bpy.ops.wm.read_homefile(use_factory_startup=True, use_empty=True)
    result = bpy.ops.wm.alembic_import(filepath=abc_path)
    imported = [o for o in bpy.context.scene.objects if o.type == "CURVES"]
    facts["alembic"] = {"result": sorted(result), "objects": len(imported)}
    if imported:
        f = curves_facts(imported[0])
        radius = np.empty(len(imported[0].data.points), np.float32)
        imported[0].data.attributes["radius"].data.foreach_get("value", radius)
        facts["alembic"].update(
            curves=f["curves"],
            points=f["points"],
            radius_per_point=radius.tolist(),
            sizes_in_order=[c.points_length for c in imported[0].data.curves],
            scale=list(imported[0].matrix_world.to_scale()),
        )
    Path(out_path).write_text(json.dumps(facts))


def ui_ticks(obj) -> dict:
    """The longest gap between 5 ms ticks of this thread while a 20000-fiber fill of ``obj``
    runs in a FillJob (three fills: a gap the machine's load causes comes and goes, one a
    call that holds the GIL causes comes every time), and how a cancelled job ends."""
    import fiberfill.blender as fb
    from fiberfill.blender.job import FillJob

    shape = fb.mesh_shape(obj)
    kwargs = fb.fill_arguments(shape.bounds, count=20000, resolution=64, seed=3)
    done = {"max_gap_s": [], "ticks": [], "seconds": [], "fibers": [], "error": []}
    for _ in range(3):
        kwargs["sdf_cache"] = False  # the grid built each time: the part libigl holds
        job = FillJob(shape, kwargs).start()
        last = t0 = time.perf_counter()
        gap = 0.0
        ticks = 0
        while job.running:
            time.sleep(0.005)
            now = time.perf_counter()
            gap, last, ticks = max(gap, now - last), now, ticks + 1
        done["max_gap_s"].append(gap)
        done["ticks"].append(ticks)
        done["seconds"].append(last - t0)
        done["fibers"].append(job.result.n_fibers if job.result is not None else None)
        done["error"].append(repr(job.error) if job.error else None)
    job = FillJob(shape, dict(kwargs, count=400000)).start()
    time.sleep(0.05)
    t = time.perf_counter()
    job.cancel()
    job.join(60)
    done["cancel"] = {"cancelled": job.cancelled, "running": job.running,
                      "seconds": time.perf_counter() - t}  # fmt: skip
    return done


def _parts(obj) -> int:
    """Connected parts of a mesh object (Suzanne has three: head and two eyes)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    mesh = obj.data
    edges = np.empty(2 * len(mesh.edges), np.int64)
    mesh.edges.foreach_get("vertices", edges)
    edges = edges.reshape(-1, 2)
    n = len(mesh.vertices)
    graph = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    return int(connected_components(graph, directed=False)[0])


if __name__ == "__main__":
    try:
        main(*sys.argv[1:5])
    except Exception:
        traceback.print_exc()
        sys.exit(1)
