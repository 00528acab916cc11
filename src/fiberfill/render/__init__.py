"""Pictures of an aggregate: fast previews, Mitsuba 3 renders, plots.

render reads an Aggregate and never imports the pipeline. Mitsuba and matplotlib are
imported only by the functions that need them.
"""

from .camera import VIEWS, Camera, framing_camera, view_direction
from .preview import preview, preview_image, save_png

__all__ = [
    "VIEWS",
    "Camera",
    "framing_camera",
    "preview",
    "preview_image",
    "save_png",
    "view_direction",
]
