"""The extension in the real Blender application: Debian trixie's Blender 4.3.2 in a debootstrap'd root under
Xvfb (blender.md §6). Validates and installs the built zip with Blender's own extension commands, enables it,
shows the Material tab with the panel, saves a screenshot (test artifact: build/blender_app/panel.png) and runs
apply-preset and bake through the registered operators.

Skips, loudly, only when the Debian packages cannot be fetched. Needs root (chroot), like CI here.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHROOT = Path(os.environ.get("MLS_TRIXIE_ROOT", "/opt/mls-trixie"))
PACKAGES = "blender,python3-numpy,xvfb,xauth,libgl1-mesa-dri,x11-apps,imagemagick"
ARTIFACTS = ROOT / "build" / "blender_app"


def ensure_root() -> None:
    if (CHROOT / "usr" / "bin" / "blender").exists() and (CHROOT / "usr" / "bin" / "xvfb-run").exists():
        return
    if os.geteuid() != 0:
        pytest.skip("!!! real-Blender test SKIPPED: needs root for debootstrap/chroot !!!")
    if shutil.which("debootstrap") is None:
        subprocess.run(["apt-get", "update"], capture_output=True)
        if subprocess.run(["apt-get", "install", "-y", "debootstrap"], capture_output=True).returncode != 0:
            pytest.skip("!!! real-Blender test SKIPPED: cannot install debootstrap from Debian's packages !!!")
    res = subprocess.run(["debootstrap", "--variant=minbase", f"--include={PACKAGES}", "trixie", str(CHROOT)],
                         capture_output=True, text=True, timeout=1800)
    if res.returncode != 0:
        pytest.skip("!!! real-Blender test SKIPPED: Debian trixie packages could not be fetched: "
                    + res.stderr[-300:] + " !!!")


def chroot(*cmd, timeout=600, env=None):
    full = ["chroot", str(CHROOT), "/usr/bin/env", "HOME=/root", "LANG=C.UTF-8", *(env or []), *cmd]
    return subprocess.run(full, capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_extension_in_real_blender(tmp_path):
    ensure_root()
    if not os.path.ismount(CHROOT / "proc"):
        subprocess.run(["mount", "-t", "proc", "proc", str(CHROOT / "proc")], check=True)
    # numpy comes from Debian (Blender ships it; the extension does not bundle it)
    if chroot("python3", "-c", "import numpy").returncode != 0:
        chroot("apt-get", "install", "-y", "python3-numpy", timeout=900)
    dist = tmp_path / "dist"
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "build_extension.py"), "--platforms", "linux-x64",
                          "--out", str(dist)], capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    (zpath,) = dist.glob("*.zip")
    work = CHROOT / "tmp" / "mls"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    shutil.copy2(zpath, work / zpath.name)
    shutil.copy2(ROOT / "scripts" / "blender_app_check.py", work / "check.py")
    chroot("rm", "-rf", "/root/.config/blender")
    v = chroot("blender", "--factory-startup", "-c", "extension", "validate", f"/tmp/mls/{zpath.name}")
    assert v.returncode == 0, v.stdout[-2000:] + v.stderr[-2000:]
    inst = chroot("blender", "-c", "extension", "install-file", "-r", "user_default", "-e", f"/tmp/mls/{zpath.name}",
                  timeout=900)
    assert inst.returncode == 0, inst.stdout[-2000:] + inst.stderr[-2000:]
    # open a saved copy of the default scene, so no splash screen covers the UI in the screenshot
    chroot("blender", "-b", "--python-expr", "import bpy; bpy.ops.wm.save_as_mainfile(filepath='/tmp/mls/start.blend')")
    run = chroot("xvfb-run", "-a", "-s", "-screen 0 1280x800x24", "blender", "/tmp/mls/start.blend", "--python",
                 "/tmp/mls/check.py", "--", "/tmp/mls", timeout=900)
    out = work / "result.json"
    assert out.exists(), run.stdout[-3000:] + run.stderr[-3000:]
    result = json.loads(out.read_text())
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    if (work / "panel.png").exists():
        shutil.copy2(work / "panel.png", ARTIFACTS / "panel.png")
    assert result.get("ok"), result.get("error", "") + run.stdout[-2000:]
    assert result["version"].startswith("4.3")
    assert ["preset_apply", ["FINISHED"]] in result["steps"] and ["bake", ["FINISHED"]] in result["steps"]
    assert result["bake"]["blender_version"] == "4.3" and result["node_groups"] == [f"Multilayer Skin ({result['material']})"]
    assert (ARTIFACTS / "panel.png").stat().st_size > 20_000
    # the drag: one trailing live re-bake of the last value, shown in the panel while the worker runs, and the
    # main thread never blocked for long: the heartbeat timer's longest gap, against its idle baseline (Blender
    # redrawing under Xvfb with software OpenGL takes 70–100 ms here by itself)
    live = result["live"]
    assert live["seen_busy"] and live["what"] == "live re-bake", live
    assert live["baked_melanin"] == pytest.approx(0.040, rel=1e-6) and live["ticks"] > 20, live
    assert live["max_gap_ms"] < max(1000.0, 5 * live["idle_max_gap_ms"]), live
    print("main-thread stalls (ms): idle", live["idle_max_gap_ms"], "drag + live re-bake", live["longest_gaps"])
    if (work / "panel_progress.png").exists():
        shutil.copy2(work / "panel_progress.png", ARTIFACTS / "panel_progress.png")
    assert (ARTIFACTS / "panel_progress.png").stat().st_size > 20_000
