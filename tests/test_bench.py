"""The speed/error benchmark: contract keys and sanity of what it measures (timings are not asserted)."""

import json
import subprocess
import sys

import pytest


@pytest.mark.slow
def test_bench_quick_json_and_plot(tmp_path):
    plot = tmp_path / "pareto.png"
    res = subprocess.run([sys.executable, "-m", "multilayer_skin", "bench", "--quick", "--json", "--plot", str(plot)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    rows = json.loads(res.stdout)
    for row in rows:
        assert {"method", "setting", "time_ms", "error_vs_converged", "error_vs_mc"} <= set(row)
    methods = {r["method"] for r in rows}
    assert {"dipole", "multipole", "2D grid FFT", "Monte Carlo", "spectral sampling"} <= methods
    closed = [r for r in rows if r["setting"].startswith("closed form, tol 0.0001")][0]
    assert closed["error_vs_converged"] < 1e-3
    one_pair = [r for r in rows if r["setting"] == "1 image pairs"][0]
    assert one_pair["error_vs_converged"] > closed["error_vs_converged"]
    improved = {r["method"]: r["profile_error_vs_mc"] for r in rows
                if r["method"] in ("pbd-ad", "multipole-ad") or (r["method"] == "transport" and "(default)" in r["setting"])}
    assert improved["pbd-ad"] < 0.5 * improved["multipole-ad"]
    assert improved["transport"] < improved["pbd-ad"]  # the default model's R(r) against the MC
    skin = {r["setting"].split(",")[0]: r for r in rows if r["method"] == "skin profile + RGB"}
    assert skin["multipole"]["ratio"] == 1.0 and skin["transport (default)"]["ratio"] > 0
    assert [r for r in rows if r["method"] == "bake"][0]["beyond_profile_ms"] is not None
    assert [r for r in rows if r["method"] == "bake lookups"][0]["time_ms"] > 0
    mc = {r["setting"]: r["error_vs_mc"] for r in rows if r["method"] == "Monte Carlo"}
    assert mc["10000 photons"] > 0 and plot.stat().st_size > 10_000


def test_bench_unwritable_plot_path():
    res = subprocess.run([sys.executable, "-m", "multilayer_skin", "bench", "--quick", "--plot", "/nonexistent/dir/p.png"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "--plot" in res.stderr and "Traceback" not in res.stderr
