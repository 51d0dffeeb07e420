"""The version matrix (issue #16): ``tests/matrix`` (register, bake for the running version, re-bake, the closed
loop in that Blender's Cycles for both random-walk methods, unregister) in pip bpy 4.2 LTS and 4.5 LTS (Python
3.11, each in its own ``.venv-matrix/``) and bpy 5.2 LTS (Python 3.13 inside the Debian root of the real-Blender
test); the main suite runs the same file in pip bpy 5.0. ``scripts/version_matrix.py`` builds the environments
(first run: ~1 GB of wheels). Also: the response tables measured in 4.2 and 5.2 agree with what the bake uses.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import version_matrix as VM  # noqa: E402


@pytest.mark.slow
@pytest.mark.parametrize("version", ["4.2", "4.5", "5.2"])
def test_addon_in_blender(version):
    if VM.MATRIX[version]["python"] == "3.13":
        from test_blender_app import ensure_root

        ensure_root()
    row = VM.run_tests(version)
    assert row["returncode"] == 0, row["output"]
    assert row["blender"].startswith(version) and "passed" in row["summary"] and "skipped" not in row["summary"]


def test_each_bake_fits_the_table_measured_in_its_blender():
    from multilayer_skin.addon.bake.cycles_model import calibration_for, semantics

    picks = {v: calibration_for(semantics(v)) for v in ("4.2", "4.5", "5.0", "5.1", "5.2", "5.4")}
    measured_in = {v: next(iter(t.values())).meta["blender_version"] for v, (t, _) in picks.items()}
    assert [measured_in[v][:3] for v in picks] == ["4.2", "4.2", "5.0", "5.0", "5.2", "5.2"]
    assert all(native for _, native in picks.values())


def test_measured_tables_agree_where_the_formulas_do():
    """Cycles' SSS formulas are the same in 4.2 and 5.0 (blender.md §1.5): their measured tables agree within the
    renders' noise (A < 1). 5.2 keeps Random Walk (Skin) and replaces Random Walk by one whose radius is the mean
    free path (σt = 1/r instead of 4π/r) and whose Base Color goes through van de Hulst's inversion: its measured
    table is the 5.0 table at the legacy albedo with the same single-scattering albedo and 4π times the radius
    (the derivation the bake used before 5.2 was measured), within interpolation of the 14-point grid."""
    import math

    from multilayer_skin.addon.bake.cycles_model import (DATA, atan_fit_albedo, calibration,
                                                         van_de_hulst_color)

    t50, t42 = calibration(), calibration(str(DATA.parent / "cycles_calibration_4.2.json"))
    t52 = calibration(str(DATA.parent / "cycles_calibration_5.2.json"))
    for m in ("RANDOM_WALK", "RANDOM_WALK_SKIN"):
        below_one = t50[m].albedo < 1.0
        assert np.abs(t42[m].total - t50[m].total).max() < 0.004
        assert np.abs(t42[m].cdf - t50[m].cdf)[below_one].max() < 0.005
    assert np.abs(t52["RANDOM_WALK_SKIN"].total - t50["RANDOM_WALK_SKIN"].total).max() < 0.004
    assert np.abs(t52["RANDOM_WALK_SKIN"].cdf - t50["RANDOM_WALK_SKIN"].cdf).max() < 0.012
    A = np.linspace(0.0, 1.0, 20001)
    A_new = van_de_hulst_color(atan_fit_albedo(A))
    new = t52["RANDOM_WALK"]
    for a_new, total, row in zip(new.albedo, new.total, new.cdf):
        a_legacy = float(np.interp(a_new, A_new, A))
        assert total == pytest.approx(float(t50["RANDOM_WALK"].total_at(a_legacy)), abs=0.004)
        derived = t50["RANDOM_WALK"].cdf_at(a_legacy, new.a_over_r / (4 * math.pi))
        assert np.abs(row - derived).max() < 0.012
