"""Build the Blender extension zips (one per platform) with the wheels Blender lacks.

Blender ships numpy but not scipy, colour-science (+ typing_extensions), iadpython or threadpoolctl. This script
downloads unmodified PyPI wheels for every target platform and for Python 3.11 (Blender 4.2–5.0) and 3.13 (5.1+),
writes a staging copy of the tree whose manifest lists them, validates it and runs Blender's own
extension builder (``blender_ext.py`` from the pip bpy wheel) with ``--split-platforms``.

    .venv/bin/python scripts/build_extension.py [--platforms linux-x64,windows-x64,macos-arm64,macos-x64]
                                                [--out dist]

numba (only used by the Monte Carlo reference) is not bundled; the add-on never needs it.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PURE = ["colour-science==0.4.6", "typing_extensions==4.16.0", "iadpython==0.5.3", "threadpoolctl==3.8.0"]
BINARY = ["scipy==1.17.1"]
PYTHONS = ["3.11", "3.13"]
PLATFORM_TAGS = {
    "linux-x64": ["manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": ["macosx_14_0_arm64", "macosx_12_0_arm64", "macosx_11_0_arm64"],
    "macos-x64": ["macosx_14_0_x86_64", "macosx_10_15_x86_64", "macosx_10_14_x86_64"],
}


def blender_ext() -> tuple[Path, Path]:
    import bpy  # noqa: F401  (the pip wheel carries Blender's scripts)

    scripts = Path(sys.modules["bpy"].__file__).resolve().parents[2]  # …/bpy/<ver>/scripts/modules/bpy
    return scripts / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py", scripts / "modules" / "_bpy_internal" / \
        "extensions" / "tags.py"


def pip_download(args: list[str], dest: Path) -> None:
    cmd = [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:", "-d", str(dest), *args]
    subprocess.run(cmd, check=True)


def download_wheels(platforms: list[str], dest: Path) -> list[Path]:
    dest.mkdir(parents=True, exist_ok=True)
    pip_download(PURE, dest)
    for plat in platforms:
        for py in PYTHONS:
            tags = [x for t in PLATFORM_TAGS[plat] for x in ("--platform", t)]
            pip_download([*BINARY, "--python-version", py, "--implementation", "cp", *tags], dest)
    return sorted(dest.glob("*.whl"))


def wheel_platform(name: str) -> str | None:
    for plat, tags in PLATFORM_TAGS.items():
        if any(t.split("_", 1)[0] in name and t.rsplit("_", 1)[-1] in name for t in tags):
            if plat.startswith("linux") and "manylinux" in name and "x86_64" in name:
                return plat
            if plat == "windows-x64" and "win_amd64" in name:
                return plat
            if plat == "macos-arm64" and "macosx" in name and "arm64" in name:
                return plat
            if plat == "macos-x64" and "macosx" in name and "x86_64" in name:
                return plat
    return None


#: Not shipped in the extension: development files (mirrors [build] paths_exclude_pattern in the manifest).
SKIP_TOP = {".git", ".ci", ".venv", ".venv-matrix", ".pytest_cache", ".hypothesis", "tests", "build", "dist",
            "scripts", "docs", "wheels", "out", "pyproject.toml", "run.sh", "test.sh", "requirements.txt",
            ".gitignore"}


def stage(dest: Path, wheels: list[Path], platforms: list[str]) -> Path:
    if dest.exists():
        shutil.rmtree(dest)
    tops = [p for p in ROOT.iterdir() if p.name not in SKIP_TOP and not p.name.endswith(".egg-info")]
    for path in sorted(x for top in tops for x in ([top] + (sorted(top.rglob("*")) if top.is_dir() else []))):
        rel = path.relative_to(ROOT)
        if "__pycache__" in rel.parts or path.suffix in (".pyc", ".zip", ".blend1"):
            continue
        if path.is_file():
            target = dest / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, target)
    (dest / "wheels").mkdir(exist_ok=True)
    listed = []
    for whl in wheels:
        plat = wheel_platform(whl.name)
        if plat is None or plat in platforms:
            shutil.copy2(whl, dest / "wheels" / whl.name)
            listed.append(f"./wheels/{whl.name}")
    text = (ROOT / "blender_manifest.toml").read_text()
    text = text.replace('blender_version_min = "4.2.0"', 'blender_version_min = "4.2.0"\n\nplatforms = ['
                        + ", ".join(f'"{p}"' for p in platforms) + ']\nwheels = [\n'
                        + "".join(f'  "{w}",\n' for w in listed) + "]")
    (dest / "blender_manifest.toml").write_text(text)
    return dest


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platforms", default=",".join(PLATFORM_TAGS))
    ap.add_argument("--out", default=str(ROOT / "dist"))
    ap.add_argument("--wheels", default=str(ROOT / "build" / "wheels"), help="wheel cache folder")
    args = ap.parse_args()
    platforms = [p.strip() for p in args.platforms.split(",") if p.strip()]
    unknown = [p for p in platforms if p not in PLATFORM_TAGS]
    if unknown:
        print(f"build_extension: unknown platform(s) {unknown}; choose from {list(PLATFORM_TAGS)}", file=sys.stderr)
        return 2
    t0 = time.time()
    wheels = download_wheels(platforms, Path(args.wheels))
    src = stage(ROOT / "build" / "extension_src", wheels, platforms)
    tool, tags = blender_ext()
    subprocess.run([sys.executable, str(tool), "validate", f"--valid-tags={tags}", str(src)], check=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, str(tool), "build", "--source-dir", str(src), "--output-dir", str(out),
                    "--split-platforms", f"--valid-tags={tags}"], check=True)
    for z in sorted(out.glob("multilayer_skin-*.zip")):
        print(f"{z.name}: {z.stat().st_size / 1e6:.1f} MB")
    print(f"built in {time.time() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
