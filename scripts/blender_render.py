"""Render a mesh filled by the extension's operator in Cycles (docs/blender-bunny.png).

Runs in the bpy venv (``make blender-venv``) with the extension zip (``make
blender-extension``); Blender's user folder is build/blender-user, as in the tests::

    BLENDER_USER_RESOURCES=build/blender-user .venv-blender/bin/python \\
        scripts/blender_render.py dist/fiberfill-blender-0.1.0.zip docs/blender-bunny.png \
        ../shared/meshes/stanford-bunny-watertight.obj Z [LENS_MM]

It installs (or enables) the extension through Blender's extensions API, imports the mesh
(OBJ, with its up axis, Y by default; Suzanne without a mesh), fills it through
``bpy.ops.object.fiberfill_fill`` with the house-dust recipe, hides the mesh and renders
the hair curves with Cycles on the CPU from a camera in front of its bounding box.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import bpy
from mathutils import Vector


def main(zip_path, out, mesh=None, up="Y", lens="50", count=4000, samples=32):
    bpy.ops.wm.read_homefile(use_factory_startup=True)
    installed = Path(bpy.utils.user_resource("EXTENSIONS")) / "user_default" / "fiberfill"
    if installed.is_dir():
        bpy.ops.preferences.addon_enable(module="bl_ext.user_default.fiberfill")
    else:
        bpy.ops.extensions.package_install_files(
            filepath=zip_path, repo="user_default", enable_on_install=True
        )
    bpy.data.objects.remove(bpy.data.objects["Cube"])
    if mesh:
        forward = "NEGATIVE_Z" if up == "Y" else "Y"
        bpy.ops.wm.obj_import(filepath=mesh, up_axis=up, forward_axis=forward)
        monkey = bpy.context.selected_objects[0]
        bpy.context.view_layer.objects.active = monkey
    else:
        bpy.ops.mesh.primitive_monkey_add(location=(0, 0, 0), rotation=(0, 0, -0.45))
        monkey = bpy.context.active_object
        monkey.modifiers.new("subsurf", "SUBSURF").levels = 1
    s = monkey.fiberfill
    s.recipe, s.count, s.seed, s.resolution = "house-dust", count, 1, 96
    t = time.perf_counter()
    bpy.ops.object.fiberfill_fill()
    print(f"fill: {time.perf_counter() - t:.1f} s")
    monkey.hide_render = True

    scene = bpy.context.scene
    camera = bpy.data.objects["Camera"]
    corners = [monkey.matrix_world @ Vector(c) for c in monkey.bound_box]
    lo = Vector([min(c[i] for c in corners) for i in range(3)])
    hi = Vector([max(c[i] for c in corners) for i in range(3)])
    center, size = (lo + hi) / 2, max(hi - lo)
    camera.location = center + Vector((0.0, -2.6 * size, 0.25 * size))
    camera.rotation_euler = (1.5708 - 0.09, 0.0, 0.0)
    camera.data.lens = float(lens)
    camera.data.clip_start, camera.data.clip_end = size / 100, size * 100
    print(f"object {monkey.name}: largest side {size:.3g}")
    light = bpy.data.objects["Light"]
    light.data.type, light.data.energy = "SUN", 6.0
    light.rotation_euler = (0.9, 0.3, -0.5)
    world = scene.world
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.3, 0.3, 0.32, 1)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 1.0
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = True
    scene.render.resolution_x, scene.render.resolution_y = 800, 600
    scene.render.resolution_percentage = 100
    scene.render.filepath = out
    t = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    print(f"render: {time.perf_counter() - t:.1f} s, {out}")


if __name__ == "__main__":
    main(*sys.argv[1:6])
