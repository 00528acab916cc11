"""The studio's viewer in a Jupyter notebook: an anywidget over ``static/viewer.js``.

The widget opens no server of its own. Its page side (``static/notebook.js``) asks over
the notebook's comm for what it needs, and the widget answers from its own aggregate only
(no message names another widget, a file or a path): viewer.js and three.js as text (once
per page: notebook.js imports them from blob URLs, so nothing comes from a CDN), then the
fibers and the ghost as binary buffers in the studio's own messages (``wire``), and the
depth below the surface when colour by depth or misfit asks for it.
"""

from __future__ import annotations

import hashlib
import logging
from functools import cache

import numpy as np

from .._util import FiberfillError
from .assets import STATIC
from .wire import geometry_message, ghost_message

try:
    import anywidget
    import traitlets
except ImportError as exc:  # the notebook extra is not installed
    raise FiberfillError(
        f"fiberfill.view needs {exc.name}; install it with pip install 'fiberfill[notebook]'"
    ) from None

__all__ = ["Viewer"]

log = logging.getLogger(__name__)

COLOURS = ("kind", "depth", "misfit")


@cache
def _modules() -> dict[str, str]:
    """viewer.js and the three.js it imports, as text: what notebook.js imports."""
    read = lambda name: (STATIC / name).read_text("utf-8")  # noqa: E731
    return {"three": read("vendor/three.module.min.js"), "orbit": read("vendor/OrbitControls.js"),
            "viewer": read("viewer.js")}  # fmt: skip


@cache
def _modules_key() -> str:
    digest = hashlib.sha256()
    for text in _modules().values():
        digest.update(text.encode())
    return digest.hexdigest()[:16]


class Viewer(anywidget.AnyWidget):
    """One aggregate in the studio's viewer, inline in a notebook (``fiberfill.view``).

    Parameters
    ----------
    aggregate : Aggregate
    shape : Shape, optional
        For the ghost and the depth; default: rebuilt from ``aggregate.params["shape"]``.
    height, colour, ghost
        As ``fiberfill.view``; ``colour`` and ``ghost`` follow the controls in the page.
    """

    _esm = STATIC / "notebook.js"
    _css = STATIC / "notebook.css"
    height = traitlets.Int(480).tag(sync=True)
    colour = traitlets.Unicode("kind").tag(sync=True)
    ghost = traitlets.Bool(True).tag(sync=True)
    modules_key = traitlets.Unicode("").tag(sync=True)

    def __init__(self, aggregate, shape=None, *, height=480, colour="kind", ghost=True):
        if not (hasattr(aggregate, "points") and hasattr(aggregate, "counts")):
            raise FiberfillError(f"view takes an Aggregate, not {type(aggregate).__name__}")
        if colour not in COLOURS:
            raise FiberfillError(
                f"colour is {colour!r}; the viewer colours by {', '.join(COLOURS)}"
            )
        if not (isinstance(height, int) and 160 <= height <= 2000):
            raise FiberfillError(
                f"height is {height!r}; it must be a whole number of pixels, 160 to 2000"
            )
        super().__init__(
            height=height, colour=colour, ghost=bool(ghost), modules_key=_modules_key()
        )
        self._aggregate = aggregate
        self._shape = shape
        self._depth = None
        self.on_msg(self._answer)

    def __repr__(self) -> str:
        return f"view of {self._aggregate!r}"

    def _shape_of(self):
        if self._shape is None:
            from ..shapes import shape_from_description

            try:
                self._shape = shape_from_description(self._aggregate.params.get("shape") or {})
            except FiberfillError as exc:  # a changed mesh file: no ghost, no depth
                log.warning("view: no shape for the ghost and depth (%s)", exc)
        return self._shape

    def _bounds(self):
        shape = self._shape_of()
        if shape is not None:
            return shape.bounds
        p = np.asarray(self._aggregate.points)
        return (p.min(axis=0), p.max(axis=0)) if len(p) else (np.zeros(3), np.ones(3))

    def _answer(self, _, content, buffers) -> None:
        """The page's requests: ``ready`` (with ``modules``: whether it needs viewer.js) and
        ``depth``. Anything else, or any other key, is ignored: the answer is always this
        widget's own aggregate."""
        kind = content.get("type") if isinstance(content, dict) else None
        if kind == "ready":
            # viewer.js first, on its own: the page compiles it while the fibers come.
            if content.get("modules") is True:
                self.send({"type": "modules", "modules": _modules()})
            message = geometry_message(self._aggregate, None, self._bounds(), quantised=True)
            self.send({"type": "geometry"}, [message])
            self.send({"type": "ghost"}, [ghost_message(self._shape_of())])
        elif kind == "depth":
            self.send({"type": "depth"}, [self._depth_bytes()])

    def _depth_bytes(self) -> bytes:
        """Signed distance of every vertex to the surface (f32, < 0 inside); zeros without
        a shape. Read once, when first asked for (3.2M vertices take seconds)."""
        if self._depth is None:
            shape, points = self._shape_of(), np.asarray(self._aggregate.points)
            depth = np.zeros(len(points), np.float32)
            if shape is not None:
                for s in range(0, len(points), 1 << 18):
                    depth[s : s + (1 << 18)] = shape.sdf(points[s : s + (1 << 18)])
            self._depth = depth.tobytes()
        return self._depth
