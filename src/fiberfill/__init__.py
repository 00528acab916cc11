"""fiberfill: fill any 3D shape with crimped short fibers.

After Sakurai & Miyata, "Representation of an Aggregate Composed of Staple Fibers".
The pipeline, one module per step of the paper: ``crimp`` (§3.1 fibers), ``shapes`` and
``sdf`` (§3.2 the shape and its signed distance), ``place`` (§3.2.1 initial placement),
``fit`` (§3.2.2 adjustment), ``measure`` (fit quality), ``io`` (files).

Examples
--------
>>> import fiberfill as ff
>>> agg = ff.fill(ff.builtin("blob"), 256, crimp="t2d", length=10, rng=1)
>>> agg.measures["vertex_containment"] > 0.99
True
"""

from . import _threads  # first: it checks FIBERFILL_THREADS  # noqa: F401
from ._threads import stop_when
from ._util import FiberfillError
from .aggregate import Aggregate
from .batch import batch
from .beyond.contact import ContactParams, resolve_contacts
from .beyond.count import count_for
from .beyond.density import DepthProfile, VolumeDensity, load_density_volume
from .beyond.mixture import Recipe, load_recipe, recipe_names
from .beyond.size_stats import size_distributions
from .beyond.stats import stats
from .beyond.voxel import voxelize
from .crimp import PRESETS, Crimp, FiberKind, Lengths, crimped_fibers, preset
from .fit import FitParams
from .io import read, write
from .measure import fit_measures
from .pipeline import fill
from .sdf import SDFGrid, sdf_grid
from .shapes import (
    Blob,
    Bowl,
    Box,
    Capsule,
    Ellipsoid,
    Mesh,
    PointCloud,
    Shape,
    Sphere,
    Torus,
    builtin,
    load_mesh,
    load_point_cloud,
    shape_from_spec,
)
from .sizes import Sizes
from .staged import fill_staged
from .viewer import view

__version__ = "0.1.0"

__all__ = [
    "Aggregate",
    "Blob",
    "Box",
    "Bowl",
    "Capsule",
    "ContactParams",
    "Crimp",
    "DepthProfile",
    "Ellipsoid",
    "FiberKind",
    "FiberfillError",
    "FitParams",
    "Lengths",
    "Mesh",
    "PointCloud",
    "PRESETS",
    "Recipe",
    "SDFGrid",
    "Shape",
    "Sphere",
    "Torus",
    "batch",
    "VolumeDensity",
    "builtin",
    "count_for",
    "crimped_fibers",
    "fill",
    "fill_staged",
    "fit_measures",
    "load_density_volume",
    "load_mesh",
    "load_recipe",
    "load_point_cloud",
    "preset",
    "read",
    "recipe_names",
    "resolve_contacts",
    "sdf_grid",
    "shape_from_spec",
    "stats",
    "stop_when",
    "view",
    "size_distributions",
    "Sizes",
    "voxelize",
    "write",
]
