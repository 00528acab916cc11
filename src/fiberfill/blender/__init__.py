"""fiberfill inside Blender: the "Fill with Fibers" operator, its panel, and ``fill_object``.

``fill_object(obj, ...)`` fills a mesh object's evaluated mesh in world space and makes
(or updates) a hair-curves object of the fibers; ``register()`` and ``unregister()`` add
and remove the operator ``bpy.ops.object.fiberfill_fill``, the "Fiberfill" sidebar panel
and the Object menu entry (the extension's ``__init__.py`` calls them). Importing this
package needs no Blender; its functions import ``bpy`` when called. Nothing in fiberfill's
core imports it.

Examples
--------
>>> import bpy, fiberfill.blender as fb  # doctest: +SKIP
>>> fibers = fb.fill_object(bpy.context.active_object, count=1000, seed=1)  # doctest: +SKIP
>>> len(fibers.data.curves)  # doctest: +SKIP
1000
"""

from __future__ import annotations

from .objects import fibers_object, fill_arguments, fill_object, mesh_shape

__all__ = ["fill_object", "fibers_object", "fill_arguments", "mesh_shape", "register", "unregister"]


def register() -> None:
    """Register the operator, the settings on every object, the panel and the menu entry."""
    from . import ui

    ui.register()


def unregister() -> None:
    from . import ui

    ui.unregister()
