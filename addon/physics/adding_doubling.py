"""Exact slab-stack totals by adding-doubling (Prahl's method, via iadpython).

Adding-doubling solves the radiative transfer equation for plane-parallel
layers with full angular resolution (Radau/Gauss quadrature in μ, δ-M
Henyey–Greenstein phase function) and Fresnel boundaries. It gives total
reflectance and transmittance (no radial information) that agree with the
Monte Carlo reference to ≤ 0.5 % on the skin presets (tests/test_improved.py),
where diffusion is off by 20–200 %.

Only stacks whose layers share one refractive index are supported (iadpython
uses one quadrature for the whole sample); the media above and below may differ.

References
----------
- Prahl, S. A. (1995), "The adding-doubling method", in *Optical-Thermal
  Response of Laser-Irradiated Tissue*, Welch & van Gemert (eds.), ch. 5.
- iadpython 0.5.3 (PyPI), S. Prahl: ``Sample``, ``add_layers``,
  ``start.boundary_layer``, ``add_slide_above/below``. Its own multi-layer
  ``simple_layer_matrices`` returns the bottom-lit reflectance, so layers are
  added here with the asymmetric ``add_layers``.
- physics.md §7.3 (quadrature caveats: 16–24 points; n = 1 unstable above 24).
"""

from __future__ import annotations

import copy
import math
from functools import lru_cache

import numpy as np

from ..errors import InputError
from .blas import one_blas_thread
from .layers import Stack

#: Quadrature points (16–24 is the stable range for n = 1, physics.md §7.3).
QUAD_POINTS = 16
#: Optical thickness used for a semi-infinite layer (doubling converges long before).
SEMI_INFINITE_TAU = 1e4


def _iad():
    try:
        import iadpython
    except ImportError:  # pragma: no cover
        raise InputError("the adding-doubling model needs iadpython (pip install iadpython)", where="--model") from None
    return iadpython


def _check(stack: Stack) -> float:
    n = stack.layers[0].eta
    if any(abs(layer.eta - n) > 1e-12 for layer in stack.layers):
        raise InputError("adding-doubling needs one refractive index for all layers", where="--model")
    if not stack.layers[-1].is_semi_infinite and abs(stack.below_eta - stack.outside_eta) > 1e-12:
        # iadpython puts glass slides between the sample and air: the same medium on both sides
        raise InputError(f"adding-doubling needs the same medium above and below a finite stack "
                         f"(outside_eta {stack.outside_eta}, below_eta {stack.below_eta})", where="--model")
    if n < stack.outside_eta:
        # iadpython's quadrature is built for n ≥ 1 relative to the medium above: below it never converges
        raise InputError(f"adding-doubling needs layers at least as dense as the medium above "
                         f"(eta {n} < outside_eta {stack.outside_eta})", where="--model")
    return n


@lru_cache(maxsize=4096)
def _totals(layers: tuple[tuple[float, float, float, float], ...], n: float, n_above: float, n_below: float,
            quad: int) -> tuple[float, float]:
    iad = _iad()
    s = iad.Sample(a=0.5, b=1.0, g=0.0, d=1.0, n=n, n_above=n_above, n_below=n_below, quad_pts=quad)
    s.update_quadrature()
    mats = None
    for mua, mus, g, d in layers:
        layer = copy.copy(s)
        mut = mua + mus
        layer.a = mus / mut
        layer.b = mut * d if math.isfinite(d) else SEMI_INFINITE_TAU
        layer.g = g
        r, t = iad.combine.simple_single_layer_matrices(layer)
        mats = (r, r, t, t) if mats is None else iad.add_layers(s, *mats, r, r, t, t)
    R01, R10, T01, T10 = mats
    if n != 1.0 or n_above != 1.0 or n_below != 1.0:
        top = iad.start.boundary_layer(s, top=True)
        bottom = iad.start.boundary_layer(s, top=False)
        R01, R10, T01, T10 = iad.add_slide_above(s, *top, R01, R10, T01, T10)
        R01, R10, T01, T10 = iad.add_slide_below(s, R01, R10, T01, T10, *bottom)
    ur1, ut1, _, _ = s.UX1_and_UXU(R01, T01)
    r_sp = ((n - n_above) / (n + n_above)) ** 2
    return (ur1 - r_sp) / (1.0 - r_sp), ut1 / (1.0 - r_sp)


@one_blas_thread
def stack_totals(stack: Stack, quad_points: int = QUAD_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(R_total, T_total) per channel for collimated normal incidence, per unit flux entering the top.

    T includes unscattered light. Layers given with σs′ only use g = 0 (similarity).
    """
    n = _check(stack)
    C = stack.n_channels
    R, T = np.zeros(C), np.zeros(C)
    for c in range(C):
        layers = []
        for layer in stack.layers:
            layers.append((*layer.scattering(c), float(layer.thickness_mm)))
        R[c], T[c] = _totals(tuple(layers), n / float(stack.outside_eta), 1.0, 1.0, quad_points)
    return R, T

