"""The operator "Fill with Fibers", its settings on each object, the panel and the menu entry.

Registered by the extension (``fiberfill.blender.register``). The settings are the
options of ``fiberfill fill``; where a size is 0 it is "auto", relative to the object
(``fiberfill.sizing``). A fill started from the interface runs in a worker thread (``job.FillJob``)
while a modal timer shows its progress; Esc cancels it. ``bpy.ops.object.fiberfill_fill()``
from a script (``EXEC_DEFAULT``) runs it to the end at once.
"""

from __future__ import annotations

import logging

import bpy

import fiberfill as ff
from fiberfill.settings import blender_property

from .job import FillJob
from .objects import fibers_object, fill_arguments, mesh_shape

log = logging.getLogger(__name__)

#: Live refill (on every change of a setting) only up to this many fiber vertices.
LIVE_VERTICES = 20000

_STAGES = {"grid": "signed distance", "fit": "fitting", "contact": "freeing overlaps"}


def _message(exc: BaseException) -> str:
    """The one-line message the CLI prints for ``exc`` (any other error: its type and text)."""
    if isinstance(exc, MemoryError):
        return "fiberfill: error: out of memory; ask for fewer fibers"
    if isinstance(exc, OSError) and not isinstance(exc, ff.FiberfillError):
        name = f" {exc.filename!r}" if getattr(exc, "filename", None) else ""
        return f"fiberfill: error: cannot write or read{name}: {exc.strerror or exc}"
    if not isinstance(exc, ff.FiberfillError):
        log.debug("fill failed", exc_info=exc)  # the status bar gets one line, never this
        return f"fiberfill: error: {type(exc).__name__}: {exc}"
    return f"fiberfill: error: {exc}"


def _preset_items(self, context):
    return [(name, name, c.look) for name, c in ff.PRESETS.items()]


def _recipe_items(self, context):
    items = [("NONE", "None", "one fiber kind, from the settings above")]
    return items + [(n, n, f"the shipped recipe {n}") for n in ff.recipe_names()]


def _live_update(self, context):
    settings = self
    obj = settings.id_data
    if not settings.live or not isinstance(obj, bpy.types.Object) or obj.type != "MESH":
        return
    if not any(o.get("fiberfill_source") == obj.name for o in bpy.data.objects):
        return  # live refill updates fibers made before; it never makes the first
    if settings.count_mode == "COUNT" and settings.count * settings.vertices > LIVE_VERTICES:
        settings.status = f"live refill is for up to {LIVE_VERTICES} vertices: press Fill"
        return
    try:
        shape = mesh_shape(obj)
        fibers_object(obj, ff.fill(shape, **settings_arguments(settings, shape.bounds)))
        settings.status = ""
    except Exception as exc:  # an update callback must not raise: the panel shows it
        settings.status = _message(exc)


class FiberfillSettings(bpy.types.PropertyGroup):
    """The settings of ``fiberfill fill``, kept on each mesh object."""

    crimp_mode: bpy.props.EnumProperty(
        name="Crimp",
        items=[
            ("PRESET", "Preset", "one of the paper's presets"),
            ("RANGES", "Ranges", "twist (phi) and bend (theta) ranges"),
        ],  # fmt: skip
        update=_live_update,
    )
    preset: bpy.props.EnumProperty(name="Preset", items=_preset_items, update=_live_update)
    phi_min: bpy.props.FloatProperty(name="Phi min", default=0.0, update=_live_update)
    phi_max: bpy.props.FloatProperty(name="Phi max", default=0.0, update=_live_update)
    theta_min: bpy.props.FloatProperty(name="Theta min", default=0.0, update=_live_update)
    theta_max: bpy.props.FloatProperty(name="Theta max", default=0.0, update=_live_update)
    length: bpy.props.FloatProperty(
        name="Length",
        description="fiber length; 0: a fifth of the object's largest side",
        default=0.0,
        min=0.0,
        subtype="DISTANCE",
        update=_live_update,
    )
    length_max: bpy.props.FloatProperty(
        name="Length max",
        description="draw lengths uniformly up to this; 0: every fiber has the length above",
        default=0.0,
        min=0.0,
        subtype="DISTANCE",
        update=_live_update,
    )
    vertices: bpy.props.IntProperty(**blender_property("vertices"), update=_live_update)
    orientation: bpy.props.StringProperty(**blender_property("orientation"), update=_live_update)
    count_mode: bpy.props.EnumProperty(
        name="Amount",
        items=[
            ("COUNT", "Count", "a number of fibers"),
            ("FRACTION", "Fill fraction", "fiber volume over the mesh's volume"),
        ],  # fmt: skip
        update=_live_update,
    )
    count: bpy.props.IntProperty(**blender_property("count"), update=_live_update)
    fill_fraction: bpy.props.FloatProperty(
        **blender_property("fill", label="Fill fraction") | {"default": 0.01},
        precision=4,
        update=_live_update,
    )
    radius: bpy.props.FloatProperty(
        name="Radius",
        description="fiber radius; 0: follows from the length",
        default=0.0,
        min=0.0,
        subtype="DISTANCE",
        precision=5,
        update=_live_update,
    )
    seed: bpy.props.IntProperty(name="Seed", default=1, min=0, update=_live_update)
    no_overlap: bpy.props.BoolProperty(**blender_property("no_overlap"), update=_live_update)
    flex: bpy.props.FloatProperty(
        **blender_property("flex", label="Flex") | {"default": 0.0},
        update=_live_update,
    )
    settle: bpy.props.BoolProperty(
        name="Settle",
        description="fibers fall down the scene's Z and pile up, bending (Flex sets their "
        "stiffness, 1 when 0)",
        default=False,
        update=_live_update,
    )
    flex_allowance: bpy.props.FloatProperty(
        **blender_property("flex_allowance", label="Flex allowance"), update=_live_update
    )
    fuzz_share: bpy.props.FloatProperty(
        name="Fuzz share",
        description="share of fibers that may stick out of the surface",
        default=0.0,
        min=0.0,
        max=1.0,
        update=_live_update,
    )
    fuzz_depth: bpy.props.FloatProperty(
        name="Fuzz depth", default=0.0, min=0.0, subtype="DISTANCE", update=_live_update
    )
    recipe: bpy.props.EnumProperty(name="Recipe", items=_recipe_items, update=_live_update)
    resolution: bpy.props.IntProperty(
        **blender_property("resolution", label="Grid"), update=_live_update
    )
    live: bpy.props.BoolProperty(
        name="Live",
        description=f"refill on every change (up to {LIVE_VERTICES} vertices)",
        default=False,
    )
    status: bpy.props.StringProperty(name="Status", default="")


def settings_arguments(settings, bounds) -> dict:
    """``fiberfill.fill`` keywords from an object's settings, for a mesh of these bounds."""
    recipe = None if settings.recipe == "NONE" else settings.recipe
    sized = recipe is None
    length = None
    if sized and settings.length > 0:
        length = settings.length
        if settings.length_max > 0:
            length = (settings.length, settings.length_max)
    return fill_arguments(
        bounds,
        count=settings.count if settings.count_mode == "COUNT" else None,
        fill_fraction=settings.fill_fraction if settings.count_mode == "FRACTION" else None,
        crimp=settings.preset if sized and settings.crimp_mode == "PRESET" else None,
        phi=(settings.phi_min, settings.phi_max)
        if sized and settings.crimp_mode == "RANGES"
        else None,
        theta=(settings.theta_min, settings.theta_max)
        if sized and settings.crimp_mode == "RANGES"
        else None,
        length=length,
        radius=settings.radius if sized and settings.radius > 0 else None,
        vertices=settings.vertices if sized else None,
        seed=settings.seed,
        no_overlap=settings.no_overlap,
        fuzz=(settings.fuzz_share, settings.fuzz_depth) if settings.fuzz_share > 0 else None,
        recipe=recipe,
        resolution=settings.resolution,
        orientation=settings.orientation.strip() or None,
        flex=settings.flex if settings.flex > 0 else None,
        settle="z" if settings.settle else None,
        flex_allowance=settings.flex_allowance,
    )


class OBJECT_OT_fiberfill_fill(bpy.types.Operator):
    """Fill the active mesh object with crimped fibers (a hair-curves object)"""

    bl_idname = "object.fiberfill_fill"
    bl_label = "Fill with Fibers"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.active_object is not None

    def _prepare(self, context):
        obj = context.active_object
        shape = mesh_shape(obj, context.evaluated_depsgraph_get())
        return obj, shape, settings_arguments(obj.fiberfill, shape.bounds)

    def _finish(self, obj, aggregate):
        fibers = fibers_object(obj, aggregate)
        obj.fiberfill.status = ""
        self.report({"INFO"}, f"fiberfill: {aggregate.n_fibers} fibers in {fibers.name!r}")

    def _fail(self, obj, exc):
        message = _message(exc)
        if obj is not None and obj.type == "MESH":
            obj.fiberfill.status = message
        self.report({"ERROR"}, message)
        return {"CANCELLED"}

    def execute(self, context):
        obj = context.active_object
        try:
            obj, shape, kwargs = self._prepare(context)
            self._finish(obj, ff.fill(shape, **kwargs))
        except Exception as exc:  # one line in the status bar, never a traceback
            return self._fail(obj, exc)
        return {"FINISHED"}

    def invoke(self, context, event):
        obj = context.active_object
        try:
            obj, shape, kwargs = self._prepare(context)
        except Exception as exc:
            return self._fail(obj, exc)
        self._obj, self._job = obj, FillJob(shape, kwargs).start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _end(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC":
            job.cancel()
            job.join()
            self._end(context)
            self.report({"WARNING"}, "fiberfill: cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if job.running:
            percent = round(100 * job.fraction)
            context.window_manager.progress_update(percent)
            if context.workspace is not None:
                label = _STAGES.get(job.stage, job.stage)
                context.workspace.status_text_set(f"fiberfill: {label} {percent} % (Esc cancels)")
            return {"RUNNING_MODAL"}
        self._end(context)
        if job.error is not None:
            return self._fail(self._obj, job.error)
        try:
            self._finish(self._obj, job.result)
        except Exception as exc:
            return self._fail(self._obj, exc)
        return {"FINISHED"}


class VIEW3D_PT_fiberfill(bpy.types.Panel):
    bl_label = "Fiberfill"
    bl_idname = "VIEW3D_PT_fiberfill"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Fiberfill"

    def draw(self, context):
        layout = self.layout
        obj = context.active_object
        if obj is None or obj.type != "MESH":
            layout.label(text="Select a mesh object to fill")
            return
        s = obj.fiberfill
        layout.prop(s, "recipe")
        col = layout.column()
        col.enabled = s.recipe == "NONE"
        col.prop(s, "crimp_mode", expand=True)
        if s.crimp_mode == "PRESET":
            col.prop(s, "preset")
        else:
            row = col.row(align=True)
            row.prop(s, "phi_min")
            row.prop(s, "phi_max")
            row = col.row(align=True)
            row.prop(s, "theta_min")
            row.prop(s, "theta_max")
        col.prop(s, "length")
        col.prop(s, "length_max")
        col.prop(s, "radius")
        col.prop(s, "vertices")
        layout.prop(s, "orientation")
        layout.prop(s, "count_mode", expand=True)
        layout.prop(s, "count" if s.count_mode == "COUNT" else "fill_fraction")
        layout.prop(s, "seed")
        layout.prop(s, "no_overlap")
        row = layout.row(align=True)
        row.prop(s, "flex")
        row.prop(s, "settle")
        layout.prop(s, "flex_allowance")
        row = layout.row(align=True)
        row.prop(s, "fuzz_share")
        row.prop(s, "fuzz_depth")
        layout.prop(s, "resolution")
        row = layout.row()
        row.operator(OBJECT_OT_fiberfill_fill.bl_idname, icon="OUTLINER_OB_CURVES")
        row.prop(s, "live")
        if s.status:
            layout.label(text=s.status, icon="ERROR")


def _menu(self, context):
    self.layout.operator(OBJECT_OT_fiberfill_fill.bl_idname, icon="OUTLINER_OB_CURVES")


_CLASSES = (FiberfillSettings, OBJECT_OT_fiberfill_fill, VIEW3D_PT_fiberfill)


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Object.fiberfill = bpy.props.PointerProperty(type=FiberfillSettings)
    bpy.types.VIEW3D_MT_object.append(_menu)


def unregister():
    bpy.types.VIEW3D_MT_object.remove(_menu)
    del bpy.types.Object.fiberfill
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
