"""The shadow-edge anchor in Cycles (issue #14): each model's bake across a straight shadow edge against the
project's Monte Carlo of the same skin (slow: renders and a Monte Carlo)."""

import numpy as np
import pytest

pytest.importorskip("bpy")
pytest.importorskip("numba")

from multilayer_skin.addon.blender import edge_anchor as EA  # noqa: E402
from multilayer_skin.addon.blender.render_job import stdout_to_stderr  # noqa: E402
from multilayer_skin.addon.physics.edge_response import edge_exitance  # noqa: E402
from multilayer_skin.addon.physics.profile import compute_profile  # noqa: E402
from multilayer_skin.addon.skin.presets import load_library  # noqa: E402

SKIN = load_library("/nonexistent").get("fitzpatrick_iii").skin
BANDS = [614.0, 564.0, 449.0]


@pytest.fixture(scope="module")
def edge():
    with stdout_to_stderr():
        return EA.run_edge(SKIN, BANDS, ["brdf", "multipole"], 0.4, "transport", samples=256, photons=60_000,
                           quiet=True)


@pytest.mark.slow
def test_monte_carlo_edge_is_what_the_transport_profile_predicts(edge):
    """Two methods for the same E(x): the Monte Carlo's and the transport profile's (per incident flux) agree within
    1.5 % of the lit level plus 3 × the Monte Carlo's noise, at every pixel from 0.1 to 10 mm, both under the
    rough (0.4) face the edge renders."""
    stack = EA.rgb_stack(SKIN, BANDS, 0.4)
    prof = compute_profile(stack, model="transport")
    x, mc = edge["x_mm"], edge["mc"]
    entering = 1.0 - mc["specular"]
    E = EA.pixel_average(x, lambda xx: edge_exitance(prof.r_mm, prof.R, prof.R_total, xx), edge["pixel_mm"]) * entering
    sel = (np.abs(x) >= 0.1) & (np.abs(x) <= 10.0)
    assert np.all(np.abs(E - mc["E"])[:, sel] <= 0.015 * mc["lit"][:, None] + 3 * mc["noise"][:, sel])


@pytest.mark.slow
def test_product_bake_passes_the_edge_and_brdf_only_fails_it(edge):
    """The product's bake rendered in Cycles follows the exact edge within 3 % of the lit level (plus twice the
    render's own noise floor); BRDF only, a step, misses it by more than 15 %."""
    prod, brdf = edge["models"]["multipole"], edge["models"]["brdf"]
    assert np.all(prod["max_difference"] <= 0.03 + 2 * prod["noise_fraction"]), prod["max_difference"]
    assert np.all(brdf["max_difference"] > 0.15), brdf["max_difference"]
    assert np.all(np.isfinite(prod["E"])) and np.all(prod["E"] > -0.01)
    lit = edge["mc"]["lit"]
    far = edge["x_mm"] > 8.0  # deep in the light, the render's level is the bake's stated total
    assert prod["E"][:, far].mean(axis=1) == pytest.approx(lit, rel=0.03)
    m = EA.edge_metrics(edge)
    assert m["models"]["multipole"]["passes"] == bool(np.max(prod["max_difference"]) <= 0.03)
