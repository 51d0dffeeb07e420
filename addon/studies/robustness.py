"""Robustness study: random valid stacks through every model, and the invariants every answer must keep.

The invariants are physics, not the code's own numbers: R(r), T(r) finite and ≥ 0; R + T ≤ 1 per channel;
∫R(r) 2πr dr equal to ``R_total − R_collimated + R_clamped`` (the unscattered beam reflected by the bottom face
is a δ at r = 0, and energy added where a model's R(r) is negative and reported as 0 is named, with a warning). Used by ``tests/test_fuzz.py`` (Hypothesis, bounded) and
``scripts/fuzz.py`` (≥ 10⁴ stacks, summarised in the README).
"""

from __future__ import annotations

import math
import signal
import time
import traceback
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..physics.layers import Layer, Stack
from ..physics.profile import Profile, compute_profile, disk_energy

#: The ranges random valid stacks are drawn from (log-uniform for coefficients and thickness).
RANGES = {
    "sigma_a": (1e-6, 1e3),  # 1/mm
    "sigma_s": (1e-3, 1e4),  # 1/mm
    "g": (0.0, 0.95),
    "thickness_mm": (1e-4, 50.0),  # or inf for the last layer
    "eta": (1.0, 2.0),
    "outside_eta": (1.0, 1.6),
    "below_eta": (1.0, 1.6),
}
#: Relative tolerance of ∫R 2πr dr against R_total + R_clamped (plus an absolute floor, below which energy is noise).
ENERGY_RTOL = 0.02
ENERGY_ATOL = 1e-6


def random_stack(rng: np.random.Generator, channels: int = 1, one_index: bool | None = None,
                 n_layers: int | None = None, semi_infinite: bool | None = None) -> Stack:
    """A random valid stack of 1–3 layers over :data:`RANGES`; ``one_index``: all layers share one η,
    ``semi_infinite``: the last layer is (or is not) a half-space (None: drawn at random)."""
    def logu(lo, hi, n=None):
        return np.exp(rng.uniform(math.log(lo), math.log(hi), n))

    n_layers = int(rng.integers(1, 4)) if n_layers is None else n_layers
    same = bool(rng.integers(0, 2)) if one_index is None else one_index
    eta0 = float(rng.uniform(*RANGES["eta"]))
    layers = []
    for i in range(n_layers):
        last = i == n_layers - 1
        half = (rng.random() < 0.5) if semi_infinite is None else semi_infinite
        d = math.inf if last and half else float(logu(*RANGES["thickness_mm"]))
        g = rng.uniform(*RANGES["g"], channels)
        layers.append(Layer.create(logu(*RANGES["sigma_a"], channels), sigma_s=logu(*RANGES["sigma_s"], channels),
                                   g=g, thickness_mm=d, eta=eta0 if same else float(rng.uniform(*RANGES["eta"])),
                                   name=f"layer{i + 1}"))
    return Stack(tuple(layers), float(rng.uniform(*RANGES["outside_eta"])), float(rng.uniform(*RANGES["below_eta"])))


def reflected_energy(prof: Profile) -> np.ndarray:
    """∫R(r) 2πr dr over the profile's radii (trapezoid in r, as :func:`.profile.disk_energy`)."""
    return disk_energy(prof.R, prof.r_mm)


def violations(prof: Profile) -> list[str]:
    """Every invariant the profile breaks, as short labels (empty: all kept)."""
    out = []
    for name in ("R", "T", "R_total", "T_total", "T_collimated"):
        a = np.asarray(getattr(prof, name))
        if not np.all(np.isfinite(a)):
            out.append(f"non-finite {name}")
        elif np.any(a < 0):
            out.append(f"negative {name}")
    if out:
        return out
    if np.any(prof.R_total + prof.T_total > 1.0 + 1e-9):
        out.append("R + T > 1")
    got = reflected_energy(prof)
    want = prof.R_total - prof.R_collimated + prof.R_clamped  # the parts the JSON names separately
    # relative to ∫|R| 2πr dr (R_total + R_clamped): a ringing profile's quadrature error scales with its lobes
    if np.any(np.abs(got - want) > ENERGY_RTOL * (prof.R_total + prof.R_clamped) + ENERGY_ATOL):
        out.append("∫R 2πr dr != R_total")
    return out


class TimeLimit(Exception):
    """A case ran past its time bound."""


@contextmanager
def time_limit(seconds: float):
    """Raise :class:`TimeLimit` in the main thread after ``seconds`` (SIGALRM; Unix)."""
    def fire(signum, frame):
        raise TimeLimit(f"over {seconds:g} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


@dataclass
class Outcome:
    """What one (stack, model) case gave: ``kind`` ok | refused | violation | timeout | crash."""

    kind: str
    detail: str
    seconds: float


def run_case(stack: Stack, model: str, seconds: float = 30.0, **kw) -> Outcome:
    """Profile one stack with one model under a time bound and classify the answer."""
    t0 = time.perf_counter()
    try:
        with time_limit(seconds):
            prof = compute_profile(stack, model=model, **kw)
    except InputError as exc:
        return Outcome("refused", str(exc), time.perf_counter() - t0)
    except TimeLimit as exc:
        return Outcome("timeout", str(exc), time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - a crash is what the study counts
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        return Outcome("crash", f"{type(exc).__name__} at {tb.name}: {exc}"[:200], time.perf_counter() - t0)
    bad = violations(prof)
    return Outcome("violation" if bad else "ok", "; ".join(bad), time.perf_counter() - t0)
