"""Spatially varying skin: lookups of baked values over a melanin map and a hemoglobin map.

A map value m ∈ [0, 1] sets the melanin fraction C_m = C_m0 · 2^{(m − ½)·2·span} (½ = the preset, 0 and 1 =
the preset's melanin divided / multiplied by 2^span); the hemoglobin map does the same for C_h. The lookup is
separable: each lobe's Base Color and Radius at (m, h) are the preset's values times ratio curves f_m(m) and
f_h(h), each sampled by baking the physics at ``points`` map values (same method and lobe count as the preset's
bake). In Blender the curves become piecewise-linear RGB Curves (``nodes/skin_group.py``).

The samples are independent bakes, so they run on as many threads as there are cores, each sample's own solves
in its thread (:func:`.transport.solves_in_this_thread`): a sample's Python bookkeeping, which holds the GIL,
then overlaps another's linear algebra, which does not. fitzpatrick_iii's 8 samples on 2 cores, in one process
on a slow shared host: one sample at a time with its solves split over two threads (as before) 1.6 s, two
samples at a time with split solves 1.26 s, two at a time each in its own thread 1.1 s; against the previous
code in fresh processes 9–27 % less (README, Speed against error).
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import InputError
from ..physics.transport import solves_in_this_thread
from ..skin.parameters import PARAMETER_RANGES, SkinParameters
from ..skin.presets import DEFAULT_ROUGHNESS
from .bake import BakeResult, bake

#: Octaves of variation either side of the preset (2 → ¼× … 4×).
DEFAULT_SPAN = 2.0
DEFAULT_POINTS = 5


def map_to_value(base: float, m, span: float, key: str) -> np.ndarray:
    lo, hi = PARAMETER_RANGES[key][:2]
    return np.clip(base * 2.0 ** ((np.asarray(m, dtype=float) - 0.5) * 2 * span), lo, hi)


@dataclass
class Lookup:
    key: str  # "melanin" or "hemoglobin"
    x: np.ndarray  # (P,) map values
    color_ratio: np.ndarray  # (P, lobes, 3): the Cycles lobes, then the EEVEE lobe where the bake has one
    radius_ratio: np.ndarray  # (P, lobes, 3)
    span: float

    def evaluate(self, m: float) -> tuple[np.ndarray, np.ndarray]:
        """Piecewise-linear ratios at map value m (what the node curves compute)."""
        c = np.stack([np.interp(m, self.x, self.color_ratio[:, j, k]) for j in range(self.color_ratio.shape[1])
                      for k in range(3)]).reshape(-1, 3)
        r = np.stack([np.interp(m, self.x, self.radius_ratio[:, j, k]) for j in range(self.radius_ratio.shape[1])
                      for k in range(3)]).reshape(-1, 3)
        return c, r


def _values(res: BakeResult) -> tuple[np.ndarray, np.ndarray]:
    """Base Colors and Radii (lobes, 3) of the Cycles lobes, then the EEVEE lobe where the bake has one."""
    lobes = res.lobes + (res.eevee["lobes"] if res.eevee else [])
    return (np.array([lobe["base_color"] for lobe in lobes]), np.array([lobe["radius_mm"] for lobe in lobes]))


def build_lookup(params: SkinParameters, base: BakeResult, key: str, points: int = DEFAULT_POINTS,
                 span: float = DEFAULT_SPAN, **bake_kw) -> Lookup:
    """Sample the bake along one map (melanin or hemoglobin) at ``points`` values."""
    return build_lookups(params, base, (key,), points, span, **bake_kw)[key]


#: Most threads the samples of :func:`build_lookups` run on (one per core up to this).
MAX_SAMPLE_THREADS = 4


def build_lookups(params: SkinParameters, base: BakeResult, keys=("melanin", "hemoglobin"),
                  points: int = DEFAULT_POINTS, span: float = DEFAULT_SPAN,
                  progress: Callable[[int, int], None] | None = None, cancel: threading.Event | None = None,
                  **bake_kw) -> dict[str, Lookup]:
    """The lookups of several maps ({key: :class:`Lookup`}), every map sampled at ``points`` values; the samples
    (bakes like ``base``) on up to one thread per core. ``progress(done, total)`` after each sample (from the
    thread that baked it); ``cancel`` set: no further sample starts, and :class:`.InputError` "cancelled"."""
    c0, r0 = _values(base)
    xs = np.linspace(0.0, 1.0, points)
    samples = {}  # (key, map value): the skin there; the preset itself (x = ½) is its own bake, ratio 1
    for key in keys:
        for x in xs:
            value = float(map_to_value(getattr(params, key), x, span, key))
            if value != getattr(params, key):
                samples[(key, float(x))] = params.replace(**{key: value})
    values, lock = {}, threading.Lock()

    def sample(item) -> None:
        where, skin = item
        if cancel is not None and cancel.is_set():
            raise InputError("cancelled", where="bake")
        with solves_in_this_thread():
            result = _values(_bake_like(skin, base, **bake_kw))
        with lock:
            values[where] = result
            done = len(values)
        if progress is not None:
            progress(done, len(samples))

    threads = max(1, min(MAX_SAMPLE_THREADS, os.cpu_count() or 1, len(samples)))
    with ThreadPoolExecutor(threads, thread_name_prefix="multilayer-skin-lookup") as pool:
        futures = [pool.submit(sample, item) for item in samples.items()]
        wait(futures, return_when=FIRST_EXCEPTION)
        for f in futures:  # on an error the samples not yet started are dropped
            f.cancel()
        for f in futures:
            if f.done() and not f.cancelled() and f.exception() is not None:
                raise f.exception()
    out = {}
    for key in keys:
        cr, rr = [], []
        for x in xs:
            c, r = values.get((key, float(x)), (c0, r0))
            cr.append(np.divide(c, c0, out=np.ones_like(c), where=c0 > 0))
            rr.append(np.divide(r, r0, out=np.ones_like(r), where=r0 > 0))
        out[key] = Lookup(key, xs, np.array(cr), np.array(rr), span)
    return out


def _bake_like(params: SkinParameters, base: BakeResult, **bake_kw) -> BakeResult:
    """Bake with the same engines, method and number of lobes as ``base``."""
    n = max(len(base.lobes), 1)
    bake_kw.setdefault("roughness", float(base.surface.get("roughness", DEFAULT_ROUGHNESS)))
    return bake(params, "skin", method=_method(base), max_lobes=n, min_lobes=n, tolerance=1.0, engine=base.engine,
                **bake_kw)


def _method(res: BakeResult) -> str:
    return "RANDOM_WALK" if res.method in ("RANDOM_WALK", "RANDOM_WALK_LEGACY") else "RANDOM_WALK_SKIN"


def lookup_error(params: SkinParameters, base: BakeResult, lookup: Lookup, **bake_kw) -> dict:
    """Relative error of the lookup against a direct bake at the midpoints between samples."""
    c0, r0 = _values(base)
    worst_c = worst_r = 0.0
    mids = 0.5 * (lookup.x[1:] + lookup.x[:-1])
    for m in mids:
        value = float(map_to_value(getattr(params, lookup.key), m, lookup.span, lookup.key))
        c, r = _values(_bake_like(params.replace(**{lookup.key: value}), base, **bake_kw))
        cr, rr = lookup.evaluate(m)
        worst_c = max(worst_c, float(np.max(np.abs(cr * c0 / c - 1))))
        worst_r = max(worst_r, float(np.max(np.abs(rr * r0 / r - 1))))
    return {"map": lookup.key, "points": int(lookup.x.size), "max_color_error": worst_c, "max_radius_error": worst_r}
