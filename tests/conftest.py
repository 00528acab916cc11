import os
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Mesh grids are cached by default; the tests must not read or fill the user's cache.
os.environ["FIBERFILL_CACHE_DIR"] = tempfile.mkdtemp(prefix="fiberfill-test-cache-")
MESHES = ROOT.parent / "shared" / "meshes"


def mesh_path(name: str) -> Path:
    """A real test mesh from ../shared/meshes, or skip with the reason."""
    path = MESHES / name
    if not path.is_file():
        pytest.skip(f"test mesh {path} is absent (../shared/meshes is not beside the repository)")
    return path


@pytest.fixture(scope="session")
def bunny50():
    """The original holed Stanford bunny scaled to 50 units, with its grid (built once)."""
    import fiberfill as ff

    shape = ff.load_mesh(mesh_path("stanford-bunny.ply"), scale_to=50)
    grid = ff.sdf_grid(shape, resolution=128, max_fiber_length=10.0)
    return shape, grid
