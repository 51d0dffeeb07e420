"""The version matrix (issue #16): the add-on's in-Blender tests, and optionally the Cycles response table, in
every supported Blender.

    .venv/bin/python scripts/version_matrix.py [--versions 4.2,4.5,5.0,5.2] [--calibrate] [--json OUT]

4.2 LTS and 4.5 LTS are pip ``bpy`` wheels for Python 3.11, each in its own ``.venv-matrix/<version>`` (created on
first use, ~35 s each); 5.0 is the main ``.venv``; 5.2 LTS needs Python 3.13, which runs inside the Debian trixie
root of the real-Blender test (``MLS_TRIXIE_ROOT``, default /opt/mls-trixie; it has Python 3.13 but no pip): the
cp313 wheels are downloaded here with ``pip download --python-version 3.13`` and unpacked into the root
(blender.md §8). Every version runs ``tests/matrix`` (register, bake for the running version, re-bake, the closed
loop in that version's Cycles, unregister). ``--calibrate`` also measures the Cycles response table in each
(``scripts/calibrate_cycles.py``) into ``addon/bake/data/cycles_calibration_<version>.json``; ``--calibrate-eevee``
the EEVEE table (``scripts/calibrate_eevee.py``) into ``eevee_calibration_<version>.json`` (in 5.2 at Radius 1/(4π):
its EEVEE blurs 4π wider; EEVEE in the Debian root needs Mesa's EGL, ``apt-get install libegl1 libegl-mesa0
libgl1-mesa-dri`` there).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY311 = ["numpy==1.26.4", "scipy==1.17.1", "colour-science==0.4.6", "iadpython==0.5.3", "threadpoolctl==3.8.0",
         "openimageio==3.0.21.0", "pytest==9.2.0"]
#: Python 3.13 wheels for the Debian root, without resolving (pip cannot run there): the add-on's dependencies,
#: bpy's own (requests, zstandard, cattrs and theirs) and pytest's.
PY313 = ["bpy==5.2.4", "numpy==2.3.5", "scipy==1.17.1", "colour-science==0.4.6", "typing_extensions==4.16.0",
         "threadpoolctl==3.8.0", "iadpython==0.5.3", "openimageio==3.0.21.0", "zstandard==0.26.0", "requests==2.34.2", "cattrs==26.2.1",
         "attrs==26.1.0", "certifi==2026.10.19.post1", "charset-normalizer==3.5.3", "idna==3.22", "urllib3==2.8.1",
         "pytest==9.2.0", "pluggy==1.7.0", "iniconfig==2.3.1", "packaging==26.4", "pygments==2.21.0"]
MATRIX = {
    "4.2": {"python": "3.11", "bpy": "bpy==4.2.23"},
    "4.5": {"python": "3.11", "bpy": "bpy==4.5.17"},
    "5.0": {"python": "3.11", "bpy": None},  # the main .venv (requirements.txt pins bpy 5.0.1)
    "5.2": {"python": "3.13", "bpy": "bpy==5.2.4"},
}
TRIXIE = Path(os.environ.get("MLS_TRIXIE_ROOT", "/opt/mls-trixie"))
SKIP = {".git", ".venv", ".venv-matrix", "build", "dist", "__pycache__", ".pytest_cache", ".hypothesis", "out"}


def log(msg: str) -> None:
    print(f"[matrix] {msg}", file=sys.stderr, flush=True)


def quiet(cmd: list[str]) -> None:
    """Run a set-up command; its output is shown only if it fails."""
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode:
        raise SystemExit(f"failed: {' '.join(cmd)}\n{res.stdout[-2000:]}{res.stderr[-2000:]}")


def venv_python(version: str) -> list[str]:
    """The command that runs Python with ``version``'s bpy (created on first use)."""
    spec = MATRIX[version]
    if spec["bpy"] is None:
        return [str(ROOT / ".venv" / "bin" / "python")]
    if spec["python"] == "3.13":
        return chroot_python()
    env = ROOT / ".venv-matrix" / version
    stamp = env / ".stamp"
    want = hashlib.sha256(" ".join([spec["bpy"], *PY311]).encode()).hexdigest()
    if not (stamp.is_file() and stamp.read_text() == want):
        log(f"creating {env.relative_to(ROOT)} ({spec['bpy']}, ~350 MB)")
        shutil.rmtree(env, ignore_errors=True)
        subprocess.run([sys.executable, "-m", "venv", str(env)], check=True)
        pip = [str(env / "bin" / "python"), "-m", "pip", "install", "-q"]
        quiet([*pip, spec["bpy"], *PY311])
        quiet([*pip, "--no-deps", "-e", str(ROOT)])
        stamp.write_text(want)
    return [str(env / "bin" / "python")]


def chroot_python() -> list[str]:
    """Python 3.13 inside the Debian root with the cp313 wheels unpacked and this tree copied in."""
    if not (TRIXIE / "usr" / "bin" / "python3.13").exists():
        raise SystemExit(f"no Debian trixie root with Python 3.13 at {TRIXIE} (tests/test_blender_app.py makes it)")
    site = TRIXIE / "opt" / "mls-py313"
    stamp = site / ".stamp"
    want = hashlib.sha256(" ".join(PY313).encode()).hexdigest()
    if not (stamp.is_file() and stamp.read_text() == want):
        log("downloading the Python 3.13 wheels for bpy 5.2 (~450 MB) and unpacking them into the Debian root")
        wheels = ROOT / "build" / "wheels-cp313"
        wheels.mkdir(parents=True, exist_ok=True)
        plats = [x for t in ("manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64")
                 for x in ("--platform", t)]
        quiet([sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:",
               "--python-version", "3.13", *plats, "-d", str(wheels), *PY313])
        shutil.rmtree(site, ignore_errors=True)
        site.mkdir(parents=True)
        for whl in sorted(wheels.glob("*.whl")):
            if any(whl.name.lower().startswith(p.split("==")[0].replace("-", "_").lower() + "-") for p in PY313):
                zipfile.ZipFile(whl).extractall(site)
        stamp.write_text(want)
    src = TRIXIE / "tmp" / "mls-matrix" / "src"
    shutil.rmtree(src, ignore_errors=True)
    shutil.copytree(ROOT, src / "multilayer_skin", ignore=lambda d, names: [n for n in names if n in SKIP])
    return ["chroot", str(TRIXIE), "/usr/bin/env", "HOME=/root", "LANG=C.UTF-8",
            "PYTHONPATH=/tmp/mls-matrix/src:/opt/mls-py313", "python3.13"]


def tree_in(version: str) -> Path:
    """This tree as the version's Python sees it (a copy inside the Debian root for 5.2)."""
    return Path("/tmp/mls-matrix/src/multilayer_skin") if MATRIX[version]["python"] == "3.13" else ROOT


def run_tests(version: str) -> dict:
    py = venv_python(version)
    t0 = time.time()
    res = subprocess.run([*py, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir", str(tree_in(version)),
                          str(tree_in(version) / "tests" / "matrix")], capture_output=True, text=True, timeout=1800,
                         cwd=None if MATRIX[version]["python"] == "3.13" else ROOT)
    version_line = subprocess.run([*py, "-c", "import bpy; print(bpy.app.version_string)"], capture_output=True,
                                  text=True, timeout=300).stdout.strip().splitlines()
    summary = (res.stdout.strip().splitlines() or [""])[-1]
    return {"version": version, "blender": version_line[-1] if version_line else "?", "python": MATRIX[version]["python"],
            "returncode": res.returncode, "summary": summary, "seconds": round(time.time() - t0, 1),
            "output": (res.stdout + res.stderr)[-4000:] if res.returncode else ""}


def calibrate(version: str, samples: int, engine: str = "cycles") -> Path:
    """Measure ``engine``'s (cycles or eevee) response table in ``version`` into ``<engine>_calibration_<v>.json``."""
    py = venv_python(version)
    out = f"addon/bake/data/{engine}_calibration_{version}.json"
    extra = []
    if engine == "eevee" and tuple(int(x) for x in version.split(".")) >= (5, 2):
        extra = ["--radius", str(1 / (4 * 3.141592653589793))]  # 5.2's EEVEE Radius blurs 4 pi wider (measured)
    res = subprocess.run([*py, str(tree_in(version) / "scripts" / f"calibrate_{engine}.py"), "--samples", str(samples),
                          "--out", str(tree_in(version) / out), *extra], capture_output=True, text=True, timeout=3600)
    if res.returncode:
        raise SystemExit(f"calibration in {version} failed:\n{res.stderr[-3000:]}")
    if MATRIX[version]["python"] == "3.13":
        shutil.copy2(TRIXIE / str(tree_in(version)).lstrip("/") / out, ROOT / out)
    return ROOT / out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--versions", default=",".join(MATRIX))
    ap.add_argument("--calibrate", action="store_true", help="also measure the Cycles response table in each")
    ap.add_argument("--samples", type=int, default=4096, help="calibration samples (4096)")
    ap.add_argument("--calibrate-eevee", action="store_true", help="also measure the EEVEE response table in each "
                                                                    "(scripts/calibrate_eevee.py, 64 samples)")
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args(argv)
    versions = [v.strip() for v in args.versions.split(",") if v.strip()]
    unknown = [v for v in versions if v not in MATRIX]
    if unknown:
        raise SystemExit(f"unknown version(s) {unknown}; choose from {', '.join(MATRIX)}")
    rows = []
    for v in versions:
        if args.calibrate and v != "5.0":
            log(f"{v}: calibrating ({args.samples} samples)")
            log(f"{v}: wrote {calibrate(v, args.samples).relative_to(ROOT)}")
        if args.calibrate_eevee and v != "5.0":
            log(f"{v}: calibrating EEVEE")
            log(f"{v}: wrote {calibrate(v, 64, 'eevee').relative_to(ROOT)}")
        row = run_tests(v)
        log(f"{v} (Blender {row['blender']}, Python {row['python']}): {row['summary']} in {row['seconds']} s")
        rows.append(row)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    for row in rows:
        if row["returncode"]:
            print(row["output"], file=sys.stderr)
    return 0 if all(r["returncode"] == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
