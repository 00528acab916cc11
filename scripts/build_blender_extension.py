"""Build fiberfill's Blender extension: ``dist/fiberfill-blender-VERSION.zip``.

The zip is a Blender 4.2+ extension (``blender_manifest.toml``, schema 1.0.0) whose
``wheels`` bundle fiberfill and every dependency Blender does not ship, for Python 3.11
(Blender 4.2 to 5.0) on each platform in ``PLATFORMS`` that the package index has wheels
for. Blender ships its own numpy (1.26 up to 5.0), so numpy is left out; the other
dependencies are resolved against numpy 1.26.4 so that they run on it, and the versions
found also run on numpy 2.x. Blender installs only the wheels of the platform it runs
on, with no network at install or run time. The extension's ``__init__.py`` only calls
``fiberfill.blender.register()``: the operator and panel ship inside fiberfill's wheel.

Run with ``make blender-extension``; needs pip and the package index (or pip's cache).
"""

from __future__ import annotations

import argparse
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
#: The numpy the dependencies are resolved against (Blender 4.2 to 5.0 ship 1.26).
NUMPY = "numpy==1.26.4"
PYTHON = "3.11"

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


def _run(cmd):
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def _name(wheel: Path) -> str:
    return wheel.name.split("-")[0].lower().replace("_", "-")


def build(platforms: list[str], out_dir: Path, work: Path) -> Path:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    version = project["version"]
    requirements = [r for r in project["dependencies"] if not r.lower().startswith("numpy")]
    if work.exists():
        shutil.rmtree(work)
    (work / "wheels").mkdir(parents=True)
    pip = [sys.executable, "-m", "pip", "-q", "--disable-pip-version-check"]
    _run([*pip, "wheel", "--no-deps", "-w", str(work / "own"), str(ROOT)])
    wheels = {}
    for wheel in (work / "own").glob("*.whl"):
        wheels[wheel.name] = wheel
    found = []
    for platform in platforms:
        target = work / "download" / platform
        tags = [a for tag in PLATFORMS[platform] for a in ("--platform", tag)]
        try:
            _run([*pip, "download", "--only-binary=:all:", "--python-version", PYTHON,
                  *tags, "-d", str(target), NUMPY, *requirements])  # fmt: skip
        except subprocess.CalledProcessError:
            print(f"note: no complete set of wheels for {platform}; left out", flush=True)
            continue
        found.append(platform)
        for wheel in target.glob("*.whl"):
            if _name(wheel) not in BLENDER_SHIPS:
                wheels.setdefault(wheel.name, wheel)
    if not found:
        raise SystemExit("build_blender_extension: no platform had a complete set of wheels")
    for wheel in wheels.values():
        shutil.copy2(wheel, work / "wheels" / wheel.name)
    names = sorted(wheels)
    manifest = "\n".join(
        [
            'schema_version = "1.0.0"',
            'id = "fiberfill"',
            f'version = "{version}"',
            'name = "Fiberfill"',
            'tagline = "Fill any mesh with crimped short fibers: dust, lint, tufts"',
            'maintainer = "fiberfill developers"',
            'type = "add-on"',
            'tags = ["Object", "Add Curve"]',
            'blender_version_min = "4.2.0"',
            'license = ["SPDX:MIT"]',
            f"platforms = [{', '.join(repr(p).replace(chr(39), chr(34)) for p in found)}]",
            "wheels = [",
            *[f'  "./wheels/{n}",' for n in names],
            "]",
            "",
            "[permissions]",
            'files = "Cache the signed distance grids of filled meshes"',
            "",
        ]
    )
    (work / "blender_manifest.toml").write_text(manifest)
    (work / "__init__.py").write_text(INIT)
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / f"fiberfill-blender-{version}.zip"
    tmp = out.with_suffix(".zip.tmp")
    with zipfile.ZipFile(tmp, "w") as zf:
        zf.write(work / "blender_manifest.toml", "blender_manifest.toml", zipfile.ZIP_DEFLATED)
        zf.write(work / "__init__.py", "__init__.py", zipfile.ZIP_DEFLATED)
        for n in names:  # wheels are zips already: store them
            zf.write(work / "wheels" / n, f"wheels/{n}", zipfile.ZIP_STORED)
    tmp.replace(out)
    size = out.stat().st_size / 2**20
    print(f"wrote {out.relative_to(ROOT)} ({size:.0f} MiB; {', '.join(found)}; "
          f"{len(names)} wheels)")  # fmt: skip
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--platforms",
        nargs="+",
        choices=tuple(PLATFORMS),
        default=list(PLATFORMS),
        help="Blender platforms to bundle wheels for (default: all)",
    )
    parser.add_argument("--out", type=Path, default=ROOT / "dist", help="folder of the zip")
    args = parser.parse_args(argv)
    build(args.platforms, args.out, ROOT / "build" / "blender-extension")
    return 0


if __name__ == "__main__":
    sys.exit(main())
