"""The command line: a fill end to end, and every bad input gives one line and exit 2,
with no traceback and no partial output file."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import mesh_path

import fiberfill as ff
from fiberfill.cli import main

SMALL = ["-n", "64", "--resolution", "24", "--seed", "1"]


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _assert_one_line_error(code, err, needle):
    assert code == 2
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert needle in lines[0], lines[0]


def test_fill_writes_and_info_reads(tmp_path, capsys):
    npz, obj = tmp_path / "a.npz", tmp_path / "a.obj"
    code, out, _ = _run(capsys, "fill", "builtin:sphere", *SMALL, "-o", str(npz), "-o", str(obj))
    assert code == 0
    assert "vertex containment" in out and "t2 per round" in out
    assert npz.is_file() and obj.is_file()
    code, out, _ = _run(capsys, "info", str(npz), "--json")
    data = json.loads(out)
    assert data["measures"]["fibers"] == 64 and data["params"]["seed"] == 1


def test_fill_json(capsys):
    code, out, _ = _run(capsys, "fill", "builtin:box", *SMALL, "--json", "--crimp", "t1h")
    assert code == 0
    data = json.loads(out)
    assert data["params"]["kinds"][0]["crimp"]["name"] == "t1h"
    assert 0.9 < data["measures"]["vertex_containment"] <= 1


def test_custom_angles_and_length_range(capsys):
    code, out, _ = _run(
        capsys,
        "fill",
        "builtin:blob",
        *SMALL,
        "--json",
        "--phi",
        "0",
        "20",
        "--theta",
        "-5",
        "5",
        "--length",
        "4",
        "8",
    )
    data = json.loads(out)
    assert data["params"]["kinds"][0]["crimp"]["phi_max"] == 20
    assert data["params"]["kinds"][0]["length"] == {
        "kind": "uniform",
        "a": 4.0,
        "b": 8.0,
        "lo": None,
        "hi": None,
    }


def test_presets_lists_every_table_row(capsys):
    code, out, _ = _run(capsys, "presets")
    assert code == 0
    for name in ["t1a", "t1j", "t2b", "t2d"]:
        assert name in out
    assert "[0, 36]" in out


def test_help_is_friendly(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["fill", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "examples:" in out and "theta bends" in out


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["fill", "missing.obj"], "does not exist"),
        (["fill", "builtin:cube"], "unknown built-in shape"),
        (["fill", "--theta", "5", "1"], "min must be <= max"),
        (["fill", "--phi", "30", "10"], "min must be <= max"),
        (["fill", "--length", "-1"], "must be > 0"),
        (["fill", "--length", "0"], "must be > 0"),
        (["fill", "-n", "0"], "must be > 0"),
        (["fill", "-n", "-5"], "must be > 0"),
        (["fill", "-n", "1e9"], "not a whole number"),
        (["fill", "-n", "2000000000"], "GiB"),
        (["fill", "-n", "20000000000"], "the largest is 2147483647"),
        (["fill", "--crimp", "t9x"], "unknown crimp preset"),
        (["fill", "--crimp", "t2d", "--phi", "0", "1"], "not both"),
        (["fill", "-o", "out.xyz"], "known formats"),
        (["fill", "-o", "no/such/folder/a.npz"], "does not exist"),
        (["fill", "--length", "nan"], "finite"),
        (["fill", "--radius", "-1"], "radius"),
        (["info", "missing.npz"], "does not exist"),
        (["fill", "--misfit", "bogus"], "invalid choice"),
    ],
)
def test_bad_input_one_line_exit_2(capsys, argv, needle):
    code, _, err = _run_catching(capsys, argv)
    _assert_one_line_error(code, err, needle)


def _run_catching(capsys, argv):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def test_broken_and_nan_meshes(tmp_path, capsys):
    broken = tmp_path / "broken.ply"
    broken.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n\x00\x01garbage")
    code, _, err = _run_catching(capsys, ["fill", str(broken)])
    _assert_one_line_error(code, err, "broken.ply")
    nan = tmp_path / "nan.obj"
    nan.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv nan 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    code, _, err = _run_catching(capsys, ["fill", str(nan)])
    _assert_one_line_error(code, err, "NaN")
    sheet = tmp_path / "sheet.obj"
    sheet.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n")
    code, _, err = _run_catching(capsys, ["fill", str(sheet)])
    _assert_one_line_error(code, err, "no inside")
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    code, _, err = _run_catching(capsys, ["fill", str(empty)])
    _assert_one_line_error(code, err, "no triangles")


def test_broken_npz(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 truncated")
    code, _, err = _run_catching(capsys, ["info", str(bad)])
    _assert_one_line_error(code, err, "bad.npz")


def test_full_disk_leaves_no_file(tmp_path, capsys):
    mount = tmp_path / "tiny"
    mount.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount)], capture_output=True
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs to fill up (needs root): {r.stderr.decode()}")
    try:
        target = mount / "big.npz"
        code, _, err = _run_catching(
            capsys,
            ["fill", "builtin:sphere", "-n", "2048", "--resolution", "24", "-o", str(target)],
        )
        _assert_one_line_error(code, err, "No space left")
        assert list(mount.iterdir()) == []
    finally:
        subprocess.run(["umount", str(mount)], check=False)


def test_console_script_exit_code(tmp_path):
    exe = Path(sys.executable).with_name("fiberfill")
    run = subprocess.run(
        [str(exe), "fill", str(tmp_path / "none.stl")], capture_output=True, text=True
    )
    assert run.returncode == 2
    assert run.stderr.startswith("fiberfill: error: mesh file") and "Traceback" not in run.stderr


def test_real_mesh_from_cli(tmp_path, capsys):
    path = mesh_path("stanford-bunny-closed-3k.off")
    out = tmp_path / "b.npz"
    code, _, _ = _run(capsys, "fill", str(path), "--scale-to", "50", *SMALL, "-o", str(out), "-q")
    assert code == 0
    agg = ff.read(out)
    lo, hi = agg.bounds()
    assert np.all(hi - lo < 55)


def test_a_fill_fraction_reached_within_the_length_noise_prints_no_note(capsys):
    """house-dust's random lengths miss --fill by their noise alone: no note (it printed
    "not reached without overlap" twice, with overlap allowed)."""
    assert main(["fill", "--recipe", "house-dust", "--fill", "0.01", "--seed", "2",
                     "--resolution", "48", "--measures", "none"]) == 0  # fmt: skip
    captured = capsys.readouterr()
    assert "not reached" not in captured.out + captured.err


def test_a_fill_fraction_short_says_why_once():
    """Straight fibers longer than the sphere is wide cannot fit and are dropped: the
    note names that cause, once (the library's warning does not repeat it)."""
    import subprocess
    import sys

    argv = ["fill", "builtin:sphere", "--fill", "0.001", "--length", "40", "80", "--theta",
            "0", "0", "--misfit", "drop", "--seed", "1", "--resolution", "32", "--measures",
            "none"]  # fmt: skip
    run = subprocess.run([sys.executable, "-m", "fiberfill.cli", *argv], capture_output=True,
                         text=True)  # fmt: skip
    text = run.stdout + run.stderr
    assert run.returncode == 0 and text.count("not reached") == 1, text
    assert "could not fit were dropped" in text


def test_library_warnings_are_one_line_each_and_quiet_hides_them(tmp_path, capsys, monkeypatch):
    """A cache folder that cannot be used is said on stderr, one line a warning; -q says
    nothing; a warning whose content the command prints itself is not repeated."""
    from fiberfill import cache

    blocked = tmp_path / "file"
    blocked.write_text("")
    monkeypatch.setenv("FIBERFILL_CACHE_DIR", str(blocked))
    # Not a grid an earlier test left in this process's memory (that fill reads no cache).
    monkeypatch.setattr(cache, "_memory", type(cache._memory)())
    argv = ["fill", "builtin:sphere", "-n", "10", "--resolution", "16", "--seed", "1"]
    assert main(argv) == 0
    err = capsys.readouterr().err.splitlines()
    assert err and all(line.startswith("fiberfill: warning: ") for line in err), err
    assert main([*argv[:4], "--resolution", "18", "-q"]) == 0  # a new grid: the cache again
    assert capsys.readouterr().err == ""
