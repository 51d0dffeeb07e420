"""F_dr and A against the exact integral values tabulated in physics.md §1.3."""

import numpy as np
import pytest
from multilayer_skin.addon.physics.fresnel import (
    rough_dielectric_reflectance,
    boundary_factor,
    diffuse_fresnel_reflectance,
    diffuse_fresnel_reflectance_exact,
)

# η: exact F_dr (physics.md §1.3, computed independently there)
EXACT = {0.714: 0.07681, 0.9: 0.02746, 1.1: 0.19434, 1.3: 0.44446, 1.33: 0.47195, 1.4: 0.52899, 1.5: 0.59635, 2.0: 0.79015}


@pytest.mark.parametrize("eta,value", sorted(EXACT.items()))
def test_fit_within_published_bound(eta, value):
    assert diffuse_fresnel_reflectance(eta) == pytest.approx(value, abs=0.0016)


@pytest.mark.parametrize("eta,value", sorted(EXACT.items()))
def test_exact_integral(eta, value):
    assert diffuse_fresnel_reflectance_exact(eta) == pytest.approx(value, abs=2e-4)


def test_matched_boundary_is_exactly_transparent():
    assert diffuse_fresnel_reflectance(1.0) == 0.0
    assert boundary_factor(1.0) == 1.0
    assert boundary_factor(1.0 + 1e-9) == 1.0


@pytest.mark.parametrize("n", [1.3, 1.4, 1.5])
def test_stokes_relation(n):
    # 1 − F_dr(1/n) = n² (1 − F_dr(n)) holds for the exact integral
    lhs = 1 - diffuse_fresnel_reflectance_exact(1 / n)
    rhs = n**2 * (1 - diffuse_fresnel_reflectance_exact(n))
    assert lhs == pytest.approx(rhs, rel=1e-5)


@pytest.mark.parametrize("eta", [0.05, 0.2, 0.5, 0.8, 0.99, 1.01, 1.4, 2.5, 10.0])
def test_range(eta):
    f = diffuse_fresnel_reflectance(eta)
    assert 0.0 <= f < 1.0
    assert boundary_factor(eta) >= 1.0


def test_bad_eta():
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError):
            diffuse_fresnel_reflectance(bad)


# ----------------------------------------------------------------------------- rough dielectric surface (issue #14)
def _ggx_monte_carlo(eta: float, roughness: float, n: int = 400_000, seed: int = 5) -> float:
    """A second method for E(μ = 1): GGX normals drawn with pdf D(h) cos θ_h (tan²θ_h = α² u/(1 − u)), mirrored,
    each weighted by F(cos θ_h) · G₂/G₁ (G₁ = 1 along the normal). Standard error ~1e-5 here."""
    rng = np.random.default_rng(seed)
    a2 = roughness**4
    u = rng.random(n)
    cos_h = 1.0 / np.sqrt(1.0 + a2 * u / (1.0 - u))
    cos_i = 2.0 * cos_h**2 - 1.0
    ok = cos_i > 0
    lam = 0.5 * (-1.0 + np.sqrt(1.0 + a2 * (1.0 - cos_i[ok] ** 2) / cos_i[ok] ** 2))
    r0 = ((eta - 1) / (eta + 1)) ** 2
    c = cos_h[ok]  # Fresnel from outside at cos θ = c, written out (Snell in the medium, s and p)
    ct = np.sqrt(1.0 - (1.0 - c**2) / eta**2)
    rs = (c - eta * ct) / (c + eta * ct)
    rp = (eta * c - ct) / (eta * c + ct)
    F = 0.5 * (rs**2 + rp**2)
    assert np.isclose(F.max(), r0, rtol=0.5)
    return float(np.sum(F / (1.0 + lam)) / n)


def test_smooth_surface_reflects_the_normal_fresnel_value():
    for eta in (1.33, 1.4, 1.5, 2.0):
        assert rough_dielectric_reflectance(eta, 0.0) == pytest.approx(((eta - 1) / (eta + 1)) ** 2, rel=1e-12)
    assert rough_dielectric_reflectance(1.0, 0.5) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("eta,roughness", [(1.4, 0.4), (1.4, 0.7), (1.33, 0.3), (1.5, 1.0)])
def test_rough_surface_against_a_monte_carlo(eta, roughness):
    assert rough_dielectric_reflectance(eta, roughness) == pytest.approx(_ggx_monte_carlo(eta, roughness), abs=1e-4)


def test_rough_surface_loses_energy_to_shadowing_only():
    """Single-scattering GGX stays within [0, 1] and loses energy to shadowing at high roughness (at low roughness
    it can exceed the smooth value off the normal, where facets tilted towards grazing reflect more)."""
    for mu in (1.0, 0.6, 0.2):
        vals = [rough_dielectric_reflectance(1.4, r, mu=mu) for r in (0.0, 0.3, 0.6, 0.9)]
        assert all(0 < v < 1 for v in vals) and vals[-1] < vals[0]
    with pytest.raises(ValueError, match="roughness"):
        rough_dielectric_reflectance(1.4, 1.5)
    with pytest.raises(ValueError, match="mu"):
        rough_dielectric_reflectance(1.4, 0.4, mu=0.0)


@pytest.mark.slow
def test_rough_surface_is_what_cycles_specular_layer_reflects():
    """Cycles' Principled specular layer (Base Color black) under a uniform white world, seen along the normal:
    its directional albedo, a third method. Cycles' multiscatter GGX adds a little at high roughness."""
    pytest.importorskip("bpy")
    from multilayer_skin.addon.blender.cycles_harness import specular_albedo

    for eta, roughness in ((1.4, 0.4), (1.33, 0.3), (1.45, 0.5)):
        assert specular_albedo(eta, roughness, samples=1024) == pytest.approx(
            rough_dielectric_reflectance(eta, roughness), rel=0.01)


@pytest.mark.parametrize("roughness", [0.2, 0.4, 0.7])
def test_rough_surface_transmits_reciprocally(roughness):
    """A reciprocal BTDF obeys ∫T_from_outside 2μ dμ = η² ∫T_from_inside 2μ dμ (the Stokes relation of the smooth
    case, per microfacet): the inside transmission integral, which :func:`rough_internal_reflectance` uses, against
    the outside one (≈ 0.47 and 0.93 at η = 1.4; measured equal to 1e-4)."""
    from multilayer_skin.addon.physics.fresnel import _rough_split

    x, w = np.polynomial.legendre.leggauss(48)
    mu, w = 0.5 * (x + 1), 0.5 * w
    t_out = 2 * sum(wi * m * _rough_split(1.4, roughness, m, 96, False)[1] for m, wi in zip(mu, w))
    t_in = 2 * sum(wi * m * _rough_split(1.4, roughness, m, 96, True)[1] for m, wi in zip(mu, w))
    assert t_out / t_in == pytest.approx(1.4**2, rel=1e-3)


def test_rough_surface_lets_out_what_a_smooth_one_reflects_totally():
    from multilayer_skin.addon.physics.fresnel import fresnel_unpolarised, rough_internal_reflectance

    for mu in (1.0, 0.8, 0.5, 0.2):  # smooth limit: Fresnel from inside, total beyond the critical angle
        assert rough_internal_reflectance(1.4, 0.0, mu) == pytest.approx(float(fresnel_unpolarised(np.array([mu]), 1.4)[0]))
    rough = [rough_internal_reflectance(1.4, 0.4, mu) for mu in (0.6, 0.3, 0.1)]  # beyond the critical μ 0.714
    assert all(0.7 < r < 1.0 for r in rough)


@pytest.mark.parametrize("roughness,tol", [(0.1, 3e-3), (0.4, 1e-3), (1.0, 1e-3)])
def test_rough_exit_table_against_direct_values(roughness, tol):
    """The tabulated rough face (what single scattering reads at thousands of cosines) against the direct integral
    at cosines between its nodes (measured 2e-3 at 0.1, 6e-4 at 0.4, 4e-4 at 1.0 above μ = 0.02); the vectorised
    integral equals the scalar one, and roughness 0 is the smooth Fresnel factor."""
    from multilayer_skin.addon.physics.fresnel import (
        fresnel_unpolarised,
        rough_exit_reflectance,
        rough_internal_reflectance,
        rough_internal_reflectances,
    )

    mu = np.linspace(0.02, 1.0, 397)
    direct = rough_internal_reflectances(1.4, roughness, mu)
    assert np.max(np.abs(rough_exit_reflectance(mu, 1.4, roughness) - direct)) < tol
    assert direct[100] == rough_internal_reflectance(1.4, roughness, float(mu[100]))
    assert np.array_equal(rough_exit_reflectance(mu, 1.4, 0.0), fresnel_unpolarised(mu, 1.4))
