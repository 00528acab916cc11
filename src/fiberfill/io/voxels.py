"""Voxel images for materials tools: ``.npy`` (numpy) and ``.tif`` (3D TIFF, tifffile).

The fibers are solid capsules of their radius (``voxel.voxelize``); labels 0 void, 1
fiber, 2 void inside the shape (with ``shape=``). Beside the image, ``NAME.json`` holds
the voxel size, origin, bounds, dims and labels. ``.npy`` keeps the array as
``[x, y, z]``; the TIFF stores one page per ``z`` slice (ImageJ order ZYX, with the voxel
size as spacing), which is what ImageJ/Fiji, porespy (through tifffile) and PuMA's
``import_3Dtiff`` read.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .._util import FiberfillError, atomic_path
from ..aggregate import Aggregate
from ..beyond.voxel import voxelize


def sidecar_path(path) -> Path:
    """``NAME.json`` beside ``NAME.npy`` or ``NAME.tif``."""
    return Path(path).with_suffix(".json")


def _write_sidecar(path, image, axes):
    meta = image.sidecar() | {"axes": axes, "image": Path(path).name}
    with atomic_path(sidecar_path(path)) as tmp:
        tmp.write_text(json.dumps(meta, indent=1) + "\n")


def write_npy(aggregate: Aggregate, path, *, voxel_size=None, shape=None) -> None:
    image = voxelize(aggregate, voxel_size, shape=shape)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.save(fh, image.values)
    _write_sidecar(path, image, "xyz")


def write_tif(aggregate: Aggregate, path, *, voxel_size=None, shape=None) -> None:
    try:
        import tifffile
    except ImportError:
        raise FiberfillError(
            "3D TIFF output needs tifffile: pip install tifffile (or fiberfill[materials])"
        ) from None
    image = voxelize(aggregate, voxel_size, shape=shape)
    h = image.voxel_size
    zyx = np.ascontiguousarray(image.values.transpose(2, 1, 0))
    with atomic_path(path) as tmp:
        tifffile.imwrite(
            tmp,
            zyx,
            imagej=True,
            resolution=(1.0 / h, 1.0 / h),
            metadata={"spacing": h, "unit": "unit", "axes": "ZYX"},
        )
    _write_sidecar(path, image, "zyx")
