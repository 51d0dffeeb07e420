"""F_dr and A against the exact integral values tabulated in physics.md §1.3."""

import numpy as np
import pytest
from multilayer_skin.addon.physics.fresnel import (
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
