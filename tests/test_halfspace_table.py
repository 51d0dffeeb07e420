"""The half-space table (addon/physics/halfspace_table.py): the default skin's dermis operators, and the
half-space reflection its epidermis is built from, interpolated in (albedo, k/σt) instead of one
eigen-decomposition each — against the direct solve at every point (the second method), in whole profiles,
outside its range, and its cache file."""

import math

import numpy as np
import pytest
from scipy.integrate import trapezoid

from multilayer_skin.addon.physics import halfspace_table as ht
from multilayer_skin.addon.physics import transport as tr
from multilayer_skin.addon.physics.layers import Layer, Stack
from multilayer_skin.addon.physics.models import get_model
from multilayer_skin.addon.physics.profile import compute_profile
from multilayer_skin.addon.skin.parameters import SkinParameters, skin_stack
from multilayer_skin.addon.skin.presets import DEFAULT_ROUGHNESS, load_library
from multilayer_skin.addon.skin.spectral_profile import skin_profile

KEY = next(iter(ht.TABLE_KEYS))


SOLVE = tr.halfspace_solver(KEY)


def _direct(omega, kappa):
    """One eigen-decomposition per point, batch by batch (not the worker threads' chunks)."""
    n_mu, n_phi, mu_c, g = KEY
    s = tr._slab_elements(kappa, np.ones(omega.size), omega, tr._scattering_of(*KEY), tr._streaming(n_mu, n_phi, mu_c),
                          tr.quadrature(n_mu, n_phi, mu_c), math.inf)
    return s.R, s.u


def test_table_matches_direct_solves():
    """At 2000 random points over the whole range (ω 0.3 … 1 − 10⁻⁶, κ 10⁻⁶ … 10³, and κ = 0): R and u within 5e-5
    of their largest entry (measured 2.3e-5 / 3.1e-5), against the eigen-decomposition at that very point."""
    rng = np.random.default_rng(7)
    omega = 1.0 - np.exp(rng.uniform(math.log(1e-6), math.log(0.7), 2000))
    kappa = np.exp(rng.uniform(math.log(1e-6), math.log(1e3), 2000))
    kappa[:50] = 0.0
    assert ht.covered(omega, kappa).all()
    R, u = ht.lookup(ht.table(KEY, SOLVE), omega, kappa)
    R_d, u_d = _direct(omega, kappa)
    scale_R = np.abs(R_d).reshape(R_d.shape[0], -1).max(axis=1)
    assert np.all(np.abs(R - R_d).reshape(R.shape[0], -1).max(axis=1) <= 5e-5 * scale_R)
    assert np.all(np.abs(u - u_d).max(axis=1) <= 5e-5 * np.abs(u_d).max(axis=1))


def test_one_triangle_of_R_carries_it():
    """The table keeps R as one triangle (``pack``): by reciprocity the balanced B R B⁻¹ (B = diag √(μw)) equals
    its mirror image S (B R B⁻¹)ᵀ S. Direct solves at 300 random (ω, κ), κ = 0 included, come back from their packed
    triangles within 1e-9 of their largest entry (measured 2.6e-11 from symmetric); without the mirror signs or
    the balance they would not (so the symmetry is not a formality of the packing)."""
    rng = np.random.default_rng(5)
    omega = 1.0 - np.exp(rng.uniform(math.log(1e-6), math.log(0.7), 300))
    kappa = np.exp(rng.uniform(math.log(1e-5), math.log(1e3), 300))
    kappa[:10] = 0.0
    R, _ = _direct(omega, kappa)
    scale = np.abs(R).reshape(R.shape[0], -1).max(axis=1)

    def worst(balance, mirror):
        back = ht.unpack(ht.pack(R, balance, mirror), balance, mirror)
        return float((np.abs(back - R).reshape(R.shape[0], -1).max(axis=1) / scale).max())

    assert worst(SOLVE.balance, SOLVE.mirror) < 1e-9
    assert worst(SOLVE.balance, np.ones_like(SOLVE.mirror)) > 1e-3
    assert worst(np.ones_like(SOLVE.balance), SOLVE.mirror) > 1e-3


@pytest.mark.parametrize("preset, melanin_factor", [("fitzpatrick_i", 1.0), ("fitzpatrick_iii", 1.0),
                                                    ("fitzpatrick_vi", 1.0), ("fitzpatrick_vi", 4.0)])
def test_profiles_with_the_table_equal_direct_ones(preset, melanin_factor, monkeypatch):
    """A whole transport skin profile with its layers from the table against the same with every layer solved
    directly: totals within 1e-6 (they come from the azimuth-averaged solve, its half-spaces from its own table:
    measured ≤ 8e-8) and R(r) within 1e-4 wherever it is above
    10⁻⁶ of its peak. The last case is the melanin map's darkest sample: its epidermis's beam near a mode's decay
    rate once put a 1.7 % outlier into one frequency, and the spline through the frequencies rang out to
    r = 1.8 m (R(r) negative there, 37 % more light in green's clamped profile than its total)."""
    skin = load_library("/nonexistent").get(preset).skin
    skin = skin.replace(melanin=skin.melanin * melanin_factor)
    out, on_a = {}, None
    for enabled in (False, True):
        monkeypatch.setattr(ht, "ENABLED", enabled)
        get_model("transport").clear_caches()
        out[enabled] = skin_profile(skin, model="transport", roughness=DEFAULT_ROUGHNESS)[0]
        if enabled:  # the same radii as the direct profile's (each picks its own extent from its own tail)
            on_a = skin_profile(skin, out[False].r_mm, model="transport", roughness=DEFAULT_ROUGHNESS)[0]
    get_model("transport").clear_caches()
    a, b = out[False], on_a
    assert np.allclose(b.R_total, a.R_total, rtol=1e-6, atol=0)
    # the default grid ends where the tail's energy has settled to the tolerance, a threshold that the table's
    # ~1e-5 can move by a step: the two extents agree within a few %
    assert not out[True].warnings and out[True].r_mm[-1] == pytest.approx(a.r_mm[-1], rel=0.05)
    keep = a.R > 1e-6 * a.R.max(axis=1, keepdims=True)
    assert np.max(np.abs(b.R[keep] / a.R[keep] - 1.0)) < 1e-4


def test_random_skins_with_the_table_equal_direct_ones(monkeypatch):
    """Ten random skins across the parameter space the table serves (melanin 0.002–0.5, blood 0.0005–0.3, an
    epidermis 5 µm–1 mm, dermis scattering ×0.1–2; seeded): the profile with its layers from the table against
    every layer solved directly, on one radial grid from 5 µm to 20 mm: within 2e-3 wherever R is above 10⁻⁵ of its
    peak (measured ≤ 8.3e-4) and 5e-3 above 10⁻⁶ (≤ 1.5e-3; the far tails, 0.5–2 mm in blue). Before the beam was
    carried by the bordered exponential two of these ten (melanin 0.18 and 0.21) were 1 % and 0.4 % off above
    10⁻⁵, 9 % and 3.5 % above 10⁻⁶."""
    rng = np.random.default_rng(11)
    r = np.geomspace(0.005, 20.0, 160)
    for _ in range(10):
        skin = SkinParameters(melanin=float(np.exp(rng.uniform(math.log(0.002), math.log(0.5)))),
                              melanin_blend=float(rng.uniform(0.0, 1.0)),
                              hemoglobin=float(np.exp(rng.uniform(math.log(5e-4), math.log(0.3)))),
                              oxygenation=float(rng.uniform(0.0, 1.0)),
                              epidermis_mm=float(np.exp(rng.uniform(math.log(0.005), math.log(1.0)))),
                              dermis_scattering_scale=float(rng.uniform(0.1, 2.0)))
        out = {}
        for enabled in (False, True):
            monkeypatch.setattr(ht, "ENABLED", enabled)
            get_model("transport").clear_caches()
            out[enabled] = skin_profile(skin, r, model="transport", roughness=DEFAULT_ROUGHNESS)[0]
        a, b = out[False], out[True]
        for floor, tol in ((1e-5, 2e-3), (1e-6, 5e-3)):
            keep = a.R > floor * a.R.max(axis=1, keepdims=True)
            assert np.max(np.abs(b.R[keep] / a.R[keep] - 1.0)) < tol, (floor, skin)
    get_model("transport").clear_caches()


def _g08(sigma_a, sigma_s, d):
    return Layer.create(list(sigma_a), sigma_s=list(sigma_s), g=[0.8] * len(sigma_a), thickness_mm=d, eta=1.4)


@pytest.mark.parametrize("stack", [
    Stack((_g08([0.5, 2.0], [30, 25], 0.1), _g08([0.02, 0.1], [20, 15], 1.5), _g08([0.01, 0.02], [10, 8], math.inf)),
          1.0),  # three layers: a finite dermis from the table too
    Stack((_g08([0.5, 2.0], [30, 25], 1e-4), _g08([0.02, 0.1], [20, 15], math.inf)), 1.0),  # a 0.1 µm film on top
    Stack((_g08([0.5, 2.0], [30, 25], 20.0), _g08([0.02, 0.1], [20, 15], math.inf)), 1.0),  # 600 mean free paths
    Stack((_g08([1e-5, 1e-4], [30, 25], 0.3), _g08([0.02, 0.1], [20, 15], math.inf)), 1.0),  # near-conservative top
    Stack((_g08([0.1, 1.0], [9, 20], 2.0),), 1.0, 1.0),  # a slab in air, light leaving below
], ids=["three-layers", "thin-film", "thick-top", "near-conservative", "slab-in-air"])
def test_other_stacks_with_the_table_equal_direct_ones(stack, monkeypatch):
    """Beyond skin: stacks whose finite layers and half-spaces all come from the table (g 0.8, η 1.4 in air)
    against every layer solved directly, on one radial grid: R(r) within 1e-3 wherever it is above 10⁻⁴ of
    R(0.05 mm) (measured ≤ 5.2e-4, at 30 mm under the 600-mean-free-path top, whose profile is the table's u∞
    alone; ≤ 1.2e-4 in the others; 7e-5 above 1 %), ∫|ΔR| 2πr dr within 1e-4 of the total (measured ≤ 2.2e-5),
    totals and transmission within 1e-6 (the totals' azimuth-averaged half-spaces come from their own table)."""
    r = np.concatenate([[0.0], np.geomspace(0.002, 30.0, 300)])
    out = {}
    for enabled in (False, True):
        monkeypatch.setattr(ht, "ENABLED", enabled)
        get_model("transport").clear_caches()
        out[enabled] = compute_profile(stack, r, model="transport")
    get_model("transport").clear_caches()
    a, b = out[False], out[True]
    assert np.allclose(a.R_total, b.R_total, rtol=1e-6, atol=0) and np.allclose(a.T_total, b.T_total, rtol=1e-6,
                                                                                atol=1e-12)
    keep = (a.R > 1e-4 * a.R[:, [np.searchsorted(r, 0.05)]]) & (r[None, :] >= 0.01)
    assert np.max(np.abs(b.R[keep] / a.R[keep] - 1.0)) < 1e-3
    assert np.all(trapezoid(np.abs(b.R - a.R) * 2 * np.pi * r, r, axis=1) <= 1e-4 * a.R_total)


def test_outside_the_range_is_solved_directly(monkeypatch):
    """Media absorbing so strongly that their δ-M albedo is below 0.3 (wavelength 0: the epidermis and the dermis;
    wavelength 1: the dermis only) give the direct solve's spectra exactly where the table has no answer, and the
    layers in range (wavelength 2) stay within the table's accuracy."""
    derm = Layer.create([50.0, 50.0, 0.02], sigma_s=[10.0, 10.0, 20.0], g=[0.8] * 3, thickness_mm=math.inf, eta=1.4)
    epi = Layer.create([80.0, 0.5, 0.5], sigma_s=[30.0] * 3, g=[0.8] * 3, thickness_mm=0.08, eta=1.4)
    stack = Stack((epi, derm), 1.0)
    k = np.array([0.0, 0.3, 3.0, 30.0])
    out = {}
    for enabled in (False, True):
        monkeypatch.setattr(ht, "ENABLED", enabled)
        tr.clear_layer_cache()
        out[enabled] = tr.stack_spectra_batch(stack, np.repeat([0, 1, 2], 4), np.tile(k, 3), 4, 6)[0]
    tr.clear_layer_cache()
    assert np.array_equal(out[True][:4], out[False][:4])
    assert np.allclose(out[True][4:], out[False][4:], rtol=1e-4)


@pytest.mark.parametrize("preset, melanin_factor", [("fitzpatrick_iii", 1.0), ("fitzpatrick_vi", 4.0)])
def test_a_finite_layer_from_the_table_equals_the_direct_solve(preset, melanin_factor):
    """An epidermis at 21 wavelengths and 30 frequencies from the table's half-space (no eigenproblem) against the
    eigenmode solve of each element: every operator within 5e-5 of its largest entry (the table's own accuracy
    carried through; measured ≤ 2.5e-5). The second case is the darkest the melanin map reaches (fitzpatrick_vi's
    melanin × 4): there the beam's decay rate lies near a mode's in many elements, where a particular solution
    Z e^{−σt z} magnified the table's error (u 2.3 % off before the beam was carried by the bordered exponential)."""
    skin = load_library("/nonexistent").get(preset).skin
    skin = skin.replace(melanin=skin.melanin * melanin_factor)
    stack = skin_stack(skin, np.linspace(380.0, 780.0, 21))
    n_mu, n_phi, mu_c, g = KEY
    sigma_t, sigma_s, gg, _ = tr._delta_m_media(stack.layers[0], tr.legendre_order(n_mu, n_phi))
    assert np.all(gg == g)
    k = np.tile(np.concatenate([[0.0], np.geomspace(0.01, 1e3, 29)]), 21)
    st, ss = np.repeat(sigma_t, 30), np.repeat(sigma_s, 30)
    d = float(stack.layers[0].thickness_mm)
    args = (tr._scattering_of(*KEY), tr._streaming(n_mu, n_phi, mu_c), tr.quadrature(n_mu, n_phi, mu_c), d)
    direct = tr._slab_elements(k, st, ss, *args)
    tabled = tr._slab_from_table(ht.table(KEY, SOLVE), k, st, ss, *args)
    for name in ("R", "T", "u", "d"):
        a, b = getattr(direct, name), getattr(tabled, name)
        scale = np.abs(a).reshape(a.shape[0], -1).max(axis=1)
        assert np.all(np.abs(a - b).reshape(a.shape[0], -1).max(axis=1) <= 5e-5 * scale), name


def test_cache_file_round_trip_and_bad_files(tmp_path, monkeypatch):
    """A small lattice (fast): generated once and written to the cache folder, read back equal; a corrupt file and
    one whose values are not the current solver's are regenerated, and an unwritable folder only costs the file
    (the table still answers)."""
    monkeypatch.setattr(ht, "OMEGA_PER_DECADE", 2)
    monkeypatch.setattr(ht, "KAPPA_PER_DECADE", 2)
    monkeypatch.setenv("MULTILAYER_SKIN_CACHE", str(tmp_path))
    ht.clear_memory()
    try:
        first = ht.table(KEY, SOLVE)
        path = ht._file_for(KEY)
        assert path.exists() and path.parent == tmp_path
        ht.clear_memory()
        again = ht.table(KEY, SOLVE)
        assert all(np.array_equal(first[n], again[n]) for n in first)
        path.write_bytes(b"not a table")
        ht.clear_memory()
        assert np.array_equal(ht.table(KEY, SOLVE)["Z"], first["Z"])
        with np.load(path) as f:  # a file from another solver (its values 1 % off): regenerated, not trusted
            stale = {name: f[name] for name in f.files}
        stale["Z"] = stale["Z"] * np.float32(1.01)
        np.savez(path, **stale)
        ht.clear_memory()
        assert np.array_equal(ht.table(KEY, SOLVE)["Z"], first["Z"])
        blocked = tmp_path / "file"
        blocked.write_text("")
        monkeypatch.setenv("MULTILAYER_SKIN_CACHE", str(blocked / "sub"))
        ht.clear_memory()
        assert np.array_equal(ht.table(KEY, SOLVE)["u"], first["u"])
    finally:
        ht.clear_memory()


def test_a_new_table_replaces_its_own_stale_files_only(tmp_path, monkeypatch):
    """Saving a table removes the cache's files of the same key from another lattice and those of the first
    format (halfspace_<16 hex>.npz), and keeps another key's file and unrelated files."""
    monkeypatch.setattr(ht, "OMEGA_PER_DECADE", 2)
    monkeypatch.setattr(ht, "KAPPA_PER_DECADE", 2)
    monkeypatch.setenv("MULTILAYER_SKIN_CACHE", str(tmp_path))
    ht.clear_memory()
    path = ht._file_for(KEY)
    key_part = path.name.split("_")[1]
    stale = [tmp_path / f"halfspace_{key_part}_000000000000.npz", tmp_path / "halfspace_0123456789abcdef.npz"]
    kept = [tmp_path / "halfspace_ffffffffffff_000000000000.npz", tmp_path / "notes.txt"]
    for f in stale + kept:
        f.write_bytes(b"x")
    try:
        ht.table(KEY, SOLVE)
        assert path.exists()
        assert not any(f.exists() for f in stale)
        assert all(f.exists() for f in kept)
    finally:
        ht.clear_memory()


def test_the_cli_says_when_it_generates_the_table(tmp_path, monkeypatch, capsys):
    """A machine's first transport profile takes seconds longer while the table is generated: the CLI says so on
    stderr (a notice naming the cache file), once; the second run reads the file and says nothing. (A small
    lattice, so the test is fast.)"""
    from multilayer_skin.addon.cli import main

    monkeypatch.setattr(ht, "OMEGA_PER_DECADE", 2)
    monkeypatch.setattr(ht, "KAPPA_PER_DECADE", 2)
    monkeypatch.setenv("MULTILAYER_SKIN_CACHE", str(tmp_path))
    ht.clear_memory()
    try:
        assert main(["profile", "--preset", "fitzpatrick_iii", "--json"]) == 0
        first = capsys.readouterr().err
        assert "notice: generating the transport model's half-space table" in first and str(tmp_path) in first
        ht.clear_memory()
        get_model("transport").clear_caches()
        assert main(["profile", "--preset", "fitzpatrick_iii", "--json"]) == 0
        assert "half-space table" not in capsys.readouterr().err
        assert not ht.ON_GENERATE  # the CLI removes its hook
    finally:
        ht.clear_memory()
        get_model("transport").clear_caches()


def test_the_azimuth_averaged_table_matches_direct_solves():
    """The totals' azimuth-averaged half-spaces (24 directions, k = 0) read from their 1-D table in ln((1 − ω)/ω)
    against one eigen-decomposition each at 400 random albedos from 0.3 to 1 − 10⁻⁶: within 1e-6 of each operator's
    largest entry (measured 5e-8 for R, 9e-8 for u). Only the default skin's face and g have one."""
    n_mu, _, mu_c, g = KEY
    key = (tr.TOTALS_MU[(n_mu, 6)], 0, mu_c, g)
    tab = ht.azimuthal_table(key, tr.halfspace_solver(key))
    assert tab is not None and ht.azimuthal_table((24, 0, mu_c, 0.5), None) is None
    rng = np.random.default_rng(7)
    omega = np.clip(np.concatenate([1 - 10 ** rng.uniform(-6, np.log10(0.7), 300), rng.uniform(0.3, 1, 100)]),
                    ht.OMEGA_RANGE[0], ht.OMEGA_RANGE[1])
    R, u = ht.lookup(tab, omega, np.zeros(omega.size))
    q = tr.quadrature(key[0], 0, mu_c)
    ref = tr._slab_elements(np.zeros(omega.size), np.ones(omega.size), omega, tr._scattering_of(*key),
                            tr._streaming(key[0], 0, mu_c), q, math.inf)
    for a, b in ((ref.R, R), (ref.u, u)):
        scale = np.abs(a).reshape(omega.size, -1).max(axis=1)
        assert np.all(np.abs(a - b).reshape(omega.size, -1).max(axis=1) <= 1e-6 * scale)
