"""The README's Python example runs as written (from a scratch folder)."""

import re

from conftest import ROOT


def test_readme_python_example_runs(tmp_path, monkeypatch):
    # As written: the examples use the shipped builtin:spot, not ../shared/meshes.
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "the README has no Python example"
    monkeypatch.chdir(tmp_path)
    for code in blocks:
        assert "../shared" not in code
        exec(compile(code, "README.md", "exec"), {})
    assert (tmp_path / "spot.npz").is_file()


def test_readme_commands_need_no_repository_neighbours():
    text = (ROOT / "README.md").read_text()
    commands = [ln.strip() for ln in text.splitlines() if ln.startswith("    fiberfill ")]
    assert commands
    assert not [c for c in commands if "../shared" in c]
