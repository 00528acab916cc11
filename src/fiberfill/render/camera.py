"""The camera lives in ``fiberfill.camera``, below both ``io`` (the Mitsuba and pbrt scenes
frame the fibers with it) and ``render``; this name stays for the imports that use it."""

from ..camera import VIEWS, Camera, check_image_size, framing_camera, view_direction

__all__ = ["VIEWS", "Camera", "check_image_size", "framing_camera", "view_direction"]
