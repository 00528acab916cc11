"""The README's Python example runs as written (from a scratch folder)."""

import re

import pytest
from conftest import MESHES, ROOT


def test_readme_python_example_runs(tmp_path, monkeypatch):
    if not MESHES.is_dir():
        pytest.skip(f"{MESHES} is absent (../shared/meshes beside the repository)")
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "the README has no Python example"
    monkeypatch.chdir(tmp_path)
    for code in blocks:
        code = code.replace("../shared/meshes", str(MESHES))
        exec(compile(code, "README.md", "exec"), {})
    assert (tmp_path / "bunny.npz").is_file()
