#!/usr/bin/env python3
"""Builds the Blender add-on zip: ``meshpad_blender/`` with its dependencies vendored.

    python3 clients/blender/build_zip.py [-o dist/meshpad_blender.zip]
        [--python 3.10 --python 3.11 ...] [--platform manylinux_2_17_x86_64]

Blender's Python has no grpcio, so the zip carries ``meshpad_client`` (from clients/python)
and the wheels of its gRPC dependencies (not numpy: the add-on uses the client's numpy-free
wire layer, since some Blenders, Debian's, have no numpy), unpacked into
``meshpad_blender/_vendor``: pure-Python packages once, grpcio's compiled module once per
Python version (their file names carry the version, so they sit side by side). Wheels come
from pip (``pip download``, PyPI or pip's cache) at the versions pinned in
clients/python/requirements.txt. The zip is for one platform: the machine's by default, or
``--platform`` (pip's tag, e.g. win_amd64, macosx_11_0_arm64, manylinux_2_17_x86_64).
The default Python versions are 3.10 (Blender 3.x), 3.11 (Blender 4.x) and 3.13 (for later
releases).
"""

from __future__ import annotations

import argparse
import platform
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
CLIENT = HERE.parent / "python"
# Of the client's pins, what the add-on does not use: numpy (a Blender may lack it, and the
# add-on does without), Pillow and grpcio-tools.
NOT_VENDORED = {"grpcio-tools", "numpy", "pillow"}
# grpcio's own dependency.
EXTRA = ["typing-extensions>=4.12"]
DEFAULT_PYTHONS = ["3.10", "3.11", "3.13"]


def pins() -> list[str]:
    """The requirement lines of clients/python/requirements.txt to vendor."""
    out = []
    for line in (CLIENT / "requirements.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line and line.split("==")[0].strip().lower() not in NOT_VENDORED:
            out.append(line)
    return out + EXTRA


def this_platform() -> str:
    machine = platform.machine().lower()
    if sys.platform.startswith("linux"):
        return f"manylinux_2_17_{machine}"
    if sys.platform == "win32":
        return "win_amd64"
    if sys.platform == "darwin":
        return "macosx_11_0_arm64" if machine == "arm64" else "macosx_10_15_x86_64"
    raise SystemExit(f"no default wheel platform for {sys.platform}: pass --platform")


def download(python: str, plat: str, dest: Path) -> list[Path]:
    """The wheels of the vendored packages for one Python version and platform."""
    dest.mkdir(parents=True, exist_ok=True)
    cmd = [
        sys.executable, "-m", "pip", "download", "-q", "--disable-pip-version-check",
        "--only-binary=:all:", "--no-deps", "--implementation", "cp",
        "--python-version", python, "--platform", plat, "-d", str(dest), *pins(),
    ]
    subprocess.run(cmd, check=True)
    return sorted(dest.glob("*.whl"))


def build(out: Path, pythons: list[str], plat: str) -> Path:
    with tempfile.TemporaryDirectory() as tmp:
        stage = Path(tmp) / "meshpad_blender"
        shutil.copytree(
            HERE / "meshpad_blender", stage, ignore=shutil.ignore_patterns("__pycache__", "_vendor")
        )
        vendor = stage / "_vendor"
        shutil.copytree(
            CLIENT / "meshpad_client", vendor / "meshpad_client",
            ignore=shutil.ignore_patterns("__pycache__", "._gen.*"),
        )
        for py in pythons:
            for wheel in download(py, plat, Path(tmp) / "wheels" / py):
                with zipfile.ZipFile(wheel) as w:
                    w.extractall(vendor)
        out.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
            for f in sorted(stage.rglob("*")):
                if f.is_file():
                    z.write(f, f.relative_to(stage.parent).as_posix())
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", type=Path, default=HERE / "dist" / "meshpad_blender.zip")
    parser.add_argument(
        "--python", action="append", help=f"Blender's Python version (default {DEFAULT_PYTHONS})"
    )
    parser.add_argument("--platform", help="pip platform tag (default: this machine's)")
    args = parser.parse_args()
    out = build(args.out, args.python or DEFAULT_PYTHONS, args.platform or this_platform())
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
