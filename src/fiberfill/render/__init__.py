"""Pictures of an aggregate: fast previews, Mitsuba 3 renders, plots.

render reads an Aggregate and never imports the pipeline. Mitsuba and matplotlib are
imported only by the functions that need them.
"""

from ..camera import VIEWS, Camera, framing_camera, view_direction
from .look_render import render_look, render_turntable
from .looks import LOOKS, Look, look
from .mitsuba import choose_variant, render, render_image
from .plots import plot_convergence, plot_fibers
from .preview import preview, preview_image, save_png

__all__ = [
    "LOOKS",
    "VIEWS",
    "Camera",
    "Look",
    "choose_variant",
    "framing_camera",
    "look",
    "plot_convergence",
    "plot_fibers",
    "preview",
    "preview_image",
    "render",
    "render_image",
    "render_look",
    "render_turntable",
    "save_png",
    "view_direction",
]
