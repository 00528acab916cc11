"""Build fiberfill's Blender extension: one zip per Blender Python and platform.

``dist/fiberfill-blender-VERSION-PLATFORM-pyXY.zip`` is a Blender 4.2+ extension
(``blender_manifest.toml``, schema 1.0.0) whose ``wheels`` bundle fiberfill's own compiled
wheel and every dependency Blender does not ship, for one platform and one Blender Python:

- ``py311``: Blender 4.2 to 5.0 (Python 3.11, numpy 1.26), ``blender_version_max = "5.1.0"``;
- ``py313``: Blender 5.1 and later (Python 3.13, numpy 2.x), ``blender_version_min = "5.1.0"``.

Blender ships its own numpy, so numpy is left out; the other dependencies are resolved
against the numpy that Blender ships. fiberfill's wheel holds its compiled core
(``fiberfill._core``), so it is built here, by the Python of that version, and only for the
platform this machine is: the zips of other platforms need a wheel built on them
(``[tool.cibuildwheel]`` in pyproject.toml names them; docs/core.md says what is built and
tested). Blender installs the wheels with no network at install or run time. The
extension's ``__init__.py`` only calls ``fiberfill.blender.register()``: the operator and
panel ship inside fiberfill's wheel.

Run with ``make blender-extension``; needs pip, the package index (or pip's cache), a C++
compiler, CMake and Ninja, and a Python of each version (``--pythons``).
"""

from __future__ import annotations

import argparse
import glob
import os
import platform as _platform
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Blender platform name: pip ``--platform`` tags, newest wheels first.
PLATFORMS = {
    "linux-x64": ["manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"],
    "macos-arm64": ["macosx_14_0_arm64", "macosx_12_0_arm64", "macosx_11_0_arm64"],
    "windows-x64": ["win_amd64"],
}
#: What Blender ships in its own Python (and the extension must not bundle).
BLENDER_SHIPS = {"numpy"}
#: Per Blender Python: the numpy the dependencies are resolved against (the one Blender
#: ships) and the Blender versions that run that Python (max is exclusive).
PYTHONS = {
    "3.11": {"numpy": "numpy==1.26.4", "min": "4.2.0", "max": "5.1.0"},
    "3.13": {"numpy": "numpy>=2.0,<3", "min": "5.1.0", "max": None},
}
#: The zips must stay under this size (Blender's extensions platform's limit).
MAX_ZIP_MB = 100

INIT = '''"""Fiberfill: fill any mesh with crimped short fibers (dust, lint, cotton tufts).

The operator, panel and settings live in ``fiberfill.blender``, inside the bundled
fiberfill wheel; this file only registers them.
"""


def register():
    import fiberfill.blender

    fiberfill.blender.register()


def unregister():
    import fiberfill.blender

    fiberfill.blender.unregister()
'''


def _run(cmd, **kw):
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, **kw)


def _name(wheel: Path) -> str:
    return wheel.name.split("-")[0].lower().replace("_", "-")


def this_platform() -> str | None:
    """The Blender platform name of this machine, or None."""
    machine = _platform.machine().lower()
    if sys.platform.startswith("linux") and machine in ("x86_64", "amd64"):
        return "linux-x64"
    if sys.platform == "darwin" and machine == "arm64":
        return "macos-arm64"
    if sys.platform == "win32" and machine in ("x86_64", "amd64"):
        return "windows-x64"
    return None


def find_python(version: str) -> str | None:
    """An interpreter of ``version`` ("3.13"): this one, ``pythonX.Y`` on PATH, or a pyenv
    install; None when there is none that runs."""
    if f"{sys.version_info.major}.{sys.version_info.minor}" == version:
        return sys.executable
    home = os.environ.get("PYENV_ROOT", os.path.expanduser("~/.pyenv"))
    candidates = [shutil.which(f"python{version}")]
    candidates += sorted(glob.glob(f"{home}/versions/{version}.*/bin/python{version}"))[::-1]
    for exe in filter(None, candidates):
        ok = subprocess.run([exe, "-c", "import sys; print(sys.version_info[:2])"],
                            capture_output=True, text=True)  # fmt: skip
        if ok.returncode == 0 and ok.stdout.strip() == str(tuple(map(int, version.split(".")))):
            return exe
    return None


def own_wheel(python: str, out: Path) -> Path:
    """fiberfill's wheel built by ``python`` into ``out`` (this machine's platform)."""
    out.mkdir(parents=True, exist_ok=True)
    cmd = [python, "-m", "pip", "-q", "--disable-pip-version-check", "wheel", "--no-deps"]
    if python == sys.executable:
        cmd.append("--no-build-isolation")  # the venv has the build requirements
    _run([*cmd, "-w", str(out), str(ROOT)])
    (wheel,) = out.glob("fiberfill-*.whl")
    return wheel


def build_one(version: str, platform: str, own: Path, requirements, out_dir: Path,
              work: Path) -> Path | None:  # fmt: skip
    """The zip of one Blender Python and platform, or None when the index lacks wheels."""
    spec = PYTHONS[version]
    pip = [sys.executable, "-m", "pip", "-q", "--disable-pip-version-check"]
    target = work / "download"
    tags = [a for tag in PLATFORMS[platform] for a in ("--platform", tag)]
    try:
        _run([*pip, "download", "--only-binary=:all:", "--python-version", version,
              *tags, "-d", str(target), spec["numpy"], *requirements])  # fmt: skip
    except subprocess.CalledProcessError:
        print(f"note: no complete set of wheels for {platform}, Python {version}; left out")
        return None
    wheels = {own.name: own}
    for wheel in target.glob("*.whl"):
        if _name(wheel) not in BLENDER_SHIPS:
            wheels.setdefault(wheel.name, wheel)
    names = sorted(wheels)
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    version_lines = [f'blender_version_min = "{spec["min"]}"']
    if spec["max"]:
        version_lines.append(f'blender_version_max = "{spec["max"]}"')
    manifest = "\n".join(
        [
            'schema_version = "1.0.0"',
            'id = "fiberfill"',
            f'version = "{project["version"]}"',
            'name = "Fiberfill"',
            'tagline = "Fill any mesh with crimped short fibers: dust, lint, tufts"',
            'maintainer = "fiberfill developers"',
            'type = "add-on"',
            'tags = ["Object", "Add Curve"]',
            *version_lines,
            'license = ["SPDX:MIT"]',
            f'platforms = ["{platform}"]',
            "wheels = [",
            *[f'  "./wheels/{n}",' for n in names],
            "]",
            "",
            "[permissions]",
            'files = "Cache the signed distance grids of filled meshes"',
            "",
        ]
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    tag = "py" + version.replace(".", "")
    out = out_dir / f"fiberfill-blender-{project['version']}-{platform}-{tag}.zip"
    tmp = out.with_suffix(".zip.tmp")
    with zipfile.ZipFile(tmp, "w") as zf:
        zf.writestr("blender_manifest.toml", manifest, zipfile.ZIP_DEFLATED)
        zf.writestr("__init__.py", INIT, zipfile.ZIP_DEFLATED)
        for n in names:  # wheels are zips already: store them
            zf.write(wheels[n], f"wheels/{n}", zipfile.ZIP_STORED)
    size = tmp.stat().st_size / 2**20
    if size >= MAX_ZIP_MB:
        tmp.unlink()
        raise SystemExit(f"build_blender_extension: {out.name} is {size:.0f} MiB; "
                         f"it must stay under {MAX_ZIP_MB} MiB")  # fmt: skip
    tmp.replace(out)
    print(f"wrote {out.relative_to(ROOT) if out.is_relative_to(ROOT) else out} "
          f"({size:.0f} MiB; {len(names)} wheels)", flush=True)  # fmt: skip
    return out


def build(versions: list[str], out_dir: Path, work: Path) -> list[Path]:
    """Every zip this machine can make: its own platform, each Python found."""
    platform = this_platform()
    if platform is None:
        raise SystemExit("build_blender_extension: this machine is no Blender platform")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    requirements = [r.split(";")[0].split("#")[0].strip() for r in project["dependencies"]]
    requirements = [r for r in requirements if not r.lower().startswith("numpy")]
    if work.exists():
        shutil.rmtree(work)
    made = []
    for version in versions:
        python = find_python(version)
        if python is None:
            print(f"note: no Python {version} here; its zip (Blender "
                  f"{PYTHONS[version]['min']}+) is left out", flush=True)  # fmt: skip
            continue
        own = own_wheel(python, work / version / "own")
        zip_path = build_one(version, platform, own, requirements, out_dir, work / version)
        if zip_path is not None:
            made.append(zip_path)
    if not made:
        raise SystemExit("build_blender_extension: no zip was made")
    return made


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pythons", nargs="+", choices=tuple(PYTHONS), default=list(PYTHONS),
                        help="Blender Pythons to make a zip for (default: all)")  # fmt: skip
    parser.add_argument("--out", type=Path, default=ROOT / "dist", help="folder of the zips")
    args = parser.parse_args(argv)
    build(args.pythons, args.out, ROOT / "build" / "blender-extension")
    return 0


if __name__ == "__main__":
    sys.exit(main())
