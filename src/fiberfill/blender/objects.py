"""Blender data to fiberfill's arrays and back: the evaluated mesh in, a hair-curves object out.

Everything here calls only fiberfill's public API. ``bpy`` is imported inside the
functions, so this module imports without Blender (its pure parts, ``fill_arguments``,
are tested so); Blender's own numpy is used, 1.26 or 2.x.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

import fiberfill as ff
from fiberfill.sizing import REFERENCE_SIZE, largest_side, relative_sizes, scaled_kinds

__all__ = [
    "mesh_shape",
    "fill_arguments",
    "fibers_object",
    "fill_object",
    "FIBERS_TAG",
    "library_default",
    "COLOR_ATTRIBUTE",
]

log = logging.getLogger(__name__)

#: Custom property on a fibers object naming the mesh object it fills.
FIBERS_TAG = "fiberfill_source"
#: The colour attribute (per curve) the hair material reads. Not "color": Cycles gives an
#: Attribute node of that name black on hair curves (bpy 5.0.1), "fiber_color" it reads.
COLOR_ATTRIBUTE = "fiber_color"


def library_default(name: str):
    """The default of ``fiberfill.fill``'s keyword ``name``, from the settings schema
    (``fiberfill.settings``): front-ends keep no copy."""
    from fiberfill import settings

    return settings.default({"n_vertices": "vertices"}.get(name, name))


def mesh_shape(obj, depsgraph=None) -> ff.Mesh:
    """The evaluated mesh of ``obj`` (modifiers applied) in world space, as a fiberfill Mesh.

    Parameters
    ----------
    obj : bpy.types.Object
        A mesh object.
    depsgraph : bpy.types.Depsgraph, optional
        Default: the current context's evaluated depsgraph.

    Returns
    -------
    Mesh
        ``vertices (V, 3)`` world coordinates and ``faces (T, 3)`` of the loop triangles.
    """
    import bpy

    if obj is None:
        raise ff.FiberfillError("no active object; select a mesh object to fill")
    if obj.type != "MESH":
        raise ff.FiberfillError(
            f"object {obj.name!r} is a {obj.type.lower()}; Fill with Fibers needs a mesh object"
        )
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        mesh.calc_loop_triangles()
        vertices = np.empty(3 * len(mesh.vertices), np.float32)
        mesh.vertices.foreach_get("co", vertices)
        faces = np.empty(3 * len(mesh.loop_triangles), np.int32)
        mesh.loop_triangles.foreach_get("vertices", faces)
    finally:
        evaluated.to_mesh_clear()
    if not len(faces):
        raise ff.FiberfillError(
            f"mesh {obj.name!r} has no faces; it needs a closed surface to fill"
        )
    matrix = np.array(obj.matrix_world, np.float64)
    vertices = vertices.reshape(-1, 3).astype(np.float64) @ matrix[:3, :3].T + matrix[:3, 3]
    return ff.Mesh(vertices, faces.reshape(-1, 3), name=obj.name)


def fill_arguments(
    bounds,
    *,
    count: int | None = None,
    fill_fraction: float | None = None,
    crimp: str | None = None,
    phi: tuple[float, float] | None = None,
    theta: tuple[float, float] | None = None,
    length: float | tuple[float, float] | None = None,
    radius: float | None = None,
    vertices: int | None = None,
    seed: int | None = None,
    no_overlap: bool = False,
    fuzz: tuple[float, float] | None = None,
    recipe: str | None = None,
    resolution: int | None = None,
    orientation: str | None = None,
    flex: float | None = None,
    settle: str | None = None,
    flex_allowance: float | None = None,
) -> dict:
    """Keyword arguments of ``fiberfill.fill`` for a shape of these bounds.

    Sizes not given are relative to the shape (``fiberfill.sizing``): the length is a
    fifth of its largest side, the radius follows from the length, and a recipe's
    lengths and radii are scaled from its reference size to the shape's.

    Parameters
    ----------
    bounds : (lo (3,), hi (3,))
        The shape's bounding box, in the scene's units.
    count, fill_fraction
        Number of fibers, or the fibers' share of the volume (not both).
    crimp, phi, theta
        A crimp preset name, or twist (phi) and bend (theta) ranges in degrees.
    length : float or (min, max)
    radius, vertices, seed, no_overlap, fuzz, recipe, resolution, orientation, flex, settle,
    flex_allowance
        As ``fiberfill fill``'s options (``orientation`` applies to a recipe's kinds too;
        ``settle`` is the up axis, ``"z"`` in Blender's scenes; ``flex_allowance`` applies
        with ``flex`` or ``settle``).

    Returns
    -------
    dict
        For ``fiberfill.fill(shape, **kwargs)``.
    """
    if count is not None and fill_fraction is not None:
        raise ff.FiberfillError("give either a fiber count or a fill fraction, not both")
    if crimp is not None and (phi is not None or theta is not None):
        raise ff.FiberfillError("give either a crimp preset or phi/theta ranges, not both")
    side = largest_side(bounds)
    auto_length, auto_radius = relative_sizes(side)
    kwargs = {"rng": seed, "no_overlap": bool(no_overlap), "fuzz": fuzz}
    if orientation:
        kwargs["orientation"] = orientation
    if flex:
        kwargs["flex"] = float(flex)
    if settle:
        kwargs["settle"] = settle
    if (flex or settle) and flex_allowance is not None:
        kwargs["flex_allowance"] = float(flex_allowance)
    if resolution is not None:
        kwargs["resolution"] = int(resolution)
    if fill_fraction is not None:
        kwargs["fill_fraction"] = fill_fraction
    else:
        kwargs["count"] = library_default("count") if count is None else count
    if recipe:
        sizes = {"crimp": crimp, "phi": phi, "theta": theta, "length": length, "radius": radius,
                 "vertices": vertices}  # fmt: skip
        given = [name for name, value in sizes.items() if value is not None]
        if given:  # the settings a recipe replaces (the schema's): refused, never dropped
            raise ff.FiberfillError(
                f"a recipe sets the fiber kinds; drop {', '.join(given)} or the recipe"
            )
        kwargs["kinds"] = scaled_kinds(ff.load_recipe(recipe).kinds, side / REFERENCE_SIZE)
        return kwargs
    if phi is not None or theta is not None:
        phi, theta = phi or (0.0, 0.0), theta or (0.0, 0.0)
        kwargs["crimp"] = ff.Crimp(phi[0], phi[1], theta[0], theta[1], name="custom")
    elif crimp is not None:
        kwargs["crimp"] = crimp
    kwargs["length"] = auto_length if length is None else length
    kwargs["radius"] = auto_radius if radius is None else radius
    if vertices is not None:
        kwargs["n_vertices"] = int(vertices)
    return kwargs


def _hair_material(name: str):
    """A material named ``name``: Principled Hair BSDF coloured by the curves' colour."""
    import bpy

    material = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True
    tree = material.node_tree
    hair = next((n for n in tree.nodes if n.bl_idname == "ShaderNodeBsdfHairPrincipled"), None)
    if hair is None:
        tree.nodes.clear()
        out = tree.nodes.new("ShaderNodeOutputMaterial")
        hair = tree.nodes.new("ShaderNodeBsdfHairPrincipled")
        attr = tree.nodes.new("ShaderNodeAttribute")
        hair.location, attr.location = (-300, 0), (-600, 0)
        hair.parametrization = "COLOR"
        attr.attribute_name = COLOR_ATTRIBUTE
        tree.links.new(attr.outputs["Color"], hair.inputs["Color"])
        tree.links.new(hair.outputs[0], out.inputs["Surface"])
    return material


def fibers_object(source, aggregate: ff.Aggregate, *, collection=None):
    """Make or update the hair-curves object of ``source``'s fibers from ``aggregate``.

    One curve per fiber, ``position`` per point (world space: the object keeps an
    identity transform), ``radius`` per point, ``fiber_color`` per curve where the
    aggregate has colours, and a Principled Hair BSDF material that reads it. A second
    call for the same source replaces the curves of the same object.

    Parameters
    ----------
    source : bpy.types.Object
        The filled mesh object; the fibers object is named ``"<source> fibers"``.
    aggregate : Aggregate
        ``points (V, 3)``, ``counts (F,)``, ``radii (F,)``, optional ``colors (F, 3)``.
    collection : bpy.types.Collection, optional
        Where a new object is linked (default: the source's first collection).
    """
    import bpy

    name = f"{source.name} fibers"
    obj = next(
        (o for o in bpy.data.objects if o.get(FIBERS_TAG) == source.name and o.type == "CURVES"),
        None,
    )
    curves = bpy.data.hair_curves.new(name)
    curves.add_curves(aggregate.counts.astype(np.int32).tolist())
    curves.position_data.foreach_set("vector", aggregate.points.astype(np.float32).ravel())
    radius = curves.attributes.get("radius") or curves.attributes.new("radius", "FLOAT", "POINT")
    radius.data.foreach_set(
        "value", np.repeat(aggregate.radii.astype(np.float32), aggregate.counts)
    )
    if aggregate.colors is not None:
        color = curves.attributes.new(COLOR_ATTRIBUTE, "FLOAT_COLOR", "CURVE")
        rgba = np.ones((aggregate.n_fibers, 4), np.float32)
        rgba[:, :3] = aggregate.colors
        color.data.foreach_set("color", rgba.ravel())
    curves.materials.append(_hair_material(name))
    if obj is None:
        obj = bpy.data.objects.new(name, curves)
        obj[FIBERS_TAG] = source.name
        target = collection or (
            source.users_collection[0] if source.users_collection else bpy.context.collection
        )
        target.objects.link(obj)
    else:
        old = obj.data
        obj.data = curves
        if old.users == 0:
            bpy.data.hair_curves.remove(old)
        curves.name = name
    obj["fiberfill_fibers"] = aggregate.n_fibers
    return obj


def fill_object(
    obj,
    *,
    depsgraph=None,
    progress: Callable[[str, float], None] | None = None,
    **settings,
):
    """Fill mesh object ``obj`` with fibers; return the hair-curves object made or updated.

    Parameters
    ----------
    obj : bpy.types.Object
        A mesh object; its evaluated mesh (modifiers applied) is filled in world space.
    depsgraph : bpy.types.Depsgraph, optional
    progress : callable, optional
        ``progress(stage, fraction)``, as ``fiberfill.fill``'s.
    **settings
        ``fill_arguments``' keywords: count or fill_fraction, crimp or phi/theta, length,
        radius, vertices, seed, no_overlap, fuzz, recipe, resolution, orientation, flex,
        settle, flex_allowance.

    Returns
    -------
    bpy.types.Object
        ``"<obj> fibers"``, type ``CURVES``; its ``["fiberfill_fibers"]`` is the count.

    Examples
    --------
    >>> import bpy, fiberfill.blender as fb  # doctest: +SKIP
    >>> fibers = fb.fill_object(bpy.data.objects["Cube"], count=500, seed=1)  # doctest: +SKIP
    """
    shape = mesh_shape(obj, depsgraph)
    kwargs = fill_arguments(shape.bounds, **settings)
    aggregate = ff.fill(shape, progress=progress, **kwargs)
    log.info("filled %s with %d fibers", obj.name, aggregate.n_fibers)
    return fibers_object(obj, aggregate)
