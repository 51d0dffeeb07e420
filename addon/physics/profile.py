"""Radial reflectance/transmittance profiles of a layer stack: the public entry point.

``compute_profile(stack, model=…)`` looks the model up (:mod:`.models`), evaluates its
spectrum on one shared k-grid, takes totals at k = 0 exactly, inverts once
(:mod:`.hankel`) and adds what the model gives in r (exact single scattering of
surface-source models). The k-grid and the default radial extent follow from a
tolerance (see :func:`plan_grid`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import cumulative_trapezoid, trapezoid
from scipy.ndimage import maximum_filter1d

from ..errors import InputError
from .beam_stack import energy_guard, smoothing_width
from .hankel import LogGrid, cumulative_energy, inverse_hankel, resample, value_at_origin
from .layers import Stack
from .models import DEFAULT_TOLERANCE, get_model
from .multipole import thin_layer_weights
from .stacking import COMBINE_MODES, StackSpectra

#: Number of radii of the default radial grid (r = 0 plus a geometric series); doubled (up to 8×) while the sampled
#: profile's trapezoid misses its total by more than SAMPLED of ∫|R| 2πr dr.
DEFAULT_RADII = 128
SAMPLED = 0.005
#: The default radii end at most this many of the stack's longest length scale (diffusion length or thickness)
#: from the entry point: a profile decaying as e^{−r/ℓ} holds e^{−1000} of its energy beyond it, and the k-grid's
#: wrap-around floor lies further out.
RADIAL_REACH = 1000.0
#: The cumulative energy must stay converged over this factor in r before the default radii may end there.
SETTLED = 30.0
#: A solve whose grid leaves more than this many tolerances of the energy unresolved is redone on a finer k-grid
#: (tolerance / 100 each time, at most GRID_REFINEMENTS times); what is still missing then is named in a warning.
RESOLVED = 100.0
GRID_REFINEMENTS = 2


@dataclass
class Profile:
    """Result of :func:`compute_profile`. Profiles are per unit flux entering the top face.

    For the surface-source models (``pbd``, ``pbd-ad``, ``transport``) R diverges like 1/r at r = 0
    (sources reach the surface); the value listed at r = 0 is the one at the
    smoothing width ε = ℓ_min/20 (:func:`.beam_stack.smoothing_width`).
    """

    channels: list[str]
    r_mm: np.ndarray  # (Nr,) mm
    R: np.ndarray  # (C, Nr) 1/mm²
    T: np.ndarray  # (C, Nr) 1/mm², diffuse part
    R_total: np.ndarray  # (C,)
    T_total: np.ndarray  # (C,) diffuse + collimated
    T_collimated: np.ndarray  # (C,) unscattered part (a δ at r = 0, not in T(r))
    model: str
    combine: str
    tolerance: float
    timing_ms: float
    grid: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    #: (C,) the unscattered beam reflected by the bottom face (a δ at r = 0, in R_total, not in R(r))
    R_collimated: np.ndarray | None = None
    #: (C,) energy R(r) gains where the model's profile is negative and is reported as 0, so that
    #: ∫R 2πr dr = R_total − R_collimated + R_clamped wherever the transform resolves the profile (README
    #: "Robustness" says where it does not)
    R_clamped: np.ndarray | None = None
    #: (C,) the same for T(r): ∫T 2πr dr = T_total − T_collimated + T_clamped
    T_clamped: np.ndarray | None = None

    def __post_init__(self) -> None:
        zeros = np.zeros(len(self.channels))
        self.R_collimated = zeros if self.R_collimated is None else np.asarray(self.R_collimated, float)
        self.R_clamped = zeros.copy() if self.R_clamped is None else np.asarray(self.R_clamped, float)
        self.T_clamped = zeros.copy() if self.T_clamped is None else np.asarray(self.T_clamped, float)

    def to_json(self) -> dict:
        return {
            "channels": list(self.channels),
            "r_mm": self.r_mm.tolist(),
            "R": self.R.tolist(),
            "T": self.T.tolist(),
            "R_total": self.R_total.tolist(),
            "T_total": self.T_total.tolist(),
            "T_collimated": self.T_collimated.tolist(),
            "R_collimated": self.R_collimated.tolist(),
            "R_clamped": self.R_clamped.tolist(),
            "T_clamped": self.T_clamped.tolist(),
            "model": self.model,
            "combine": self.combine,
            "tolerance": self.tolerance,
            "timing_ms": self.timing_ms,
            "grid": self.grid,
            "warnings": list(self.warnings),
        }


def total_reflectance(stack: Stack, model: str = "multipole", combine: str = "aware") -> np.ndarray:
    """Total diffuse reflectance per channel without any inverse transform (k = 0, or adding-doubling)."""
    return get_model(model).totals(stack, combine)[0]


def _length_scales(stack: Stack) -> tuple[float, float]:
    """(smallest source distance to a face, largest diffusion length) over layers and channels, mm."""
    z_min, l_max = math.inf, 0.0
    for layer in stack.layers:
        ell = layer.mean_free_path
        z_min = min(z_min, float(ell.min()))
        if not layer.is_semi_infinite:
            d_eff, _ = thin_layer_weights(layer.thickness_mm, ell)
            z_min = min(z_min, float((d_eff - ell).min()))
        s_tr = layer.sigma_tr
        # diffusion length 1/σtr; for σa = 0 the profile decays as a power law
        inv = np.where(s_tr > 0, 1.0 / np.maximum(s_tr, 1e-300), np.inf)
        l_max = max(l_max, float(np.min([inv.max(), 1e4 * ell.max()])))
        if not layer.is_semi_infinite:
            l_max = max(l_max, layer.thickness_mm)
    return z_min, l_max


def plan_grid(stack: Stack, tolerance: float, smoothing_mm: float | None = None) -> LogGrid:
    """Log k-grid for a tolerance.

    k_max: where the slowest exponential e^{−z k} (z the smallest source
    distance to a face) has fallen to tolerance·e^{−21};
    k_min: 1e-4·tolerance below the inverse of the longest diffusion length —
    FFTLog's wrap-around error is proportional to k_min·F(0), so the grid
    reaches far below the profile's scale (each decade costs ~58 points);
    spacing: 0.04 in ln k at tolerance 1e-4, ∝ tolerance^¼.
    Measured against the exact dipole (tests/test_profile.py): ≤ 5e-4
    relative wherever R(r) > 1e-6 R(0).
    """
    z_min, l_max = _length_scales(stack)
    k_max = (math.log(1.0 / tolerance) + 21.0) / z_min
    if smoothing_mm is not None:  # spectra × e^{−(εk)²/2}: the Gaussian decides where k ends
        k_max = math.sqrt(2.0 * (math.log(1.0 / tolerance) + 21.0)) / smoothing_mm
    k_min = 1e-4 * tolerance * min(1.0 / l_max, 1.0 / z_min)
    dln = float(np.clip(0.04 * (tolerance / 1e-4) ** 0.25, 0.01, 0.1))
    n = int(2 ** math.ceil(math.log2(math.log(k_max / k_min) / dln + 1)))
    return LogGrid.create(k_min, k_max, n)


def _envelope(density: np.ndarray, span: int) -> np.ndarray:
    """Running maximum of each row over the point and the next ``span`` grid points, the last value repeated past
    the end (so a ringing lobe's zero crossings vanish): scipy's running-maximum filter, O(N) per row, its window
    shifted to start at the point (a sliding-window maximum over ``span`` + 1 values was 4× slower at skin spans)."""
    size = span + 1
    return maximum_filter1d(density, size=size, axis=-1, mode="nearest", origin=-(size // 2))


def radial_extent(functions: list[tuple[np.ndarray, np.ndarray, np.ndarray]], grid: LogGrid, tolerance: float,
                  z_min: float, r_cap: float) -> tuple[float, float, float]:
    """(r_begin mm, r_end mm, mismatch): inside r_begin every function holds at most ``tolerance`` of its energy;
    r_end is where the energy has converged on the grid, and ``mismatch`` how far it is from its total there.

    ``functions``: for R and for T, (its values on ``grid.r`` (C, N), its signed cumulative energy E(r) (C, N), its
    own total (C,), which may be negative: a diffusion model's multiply-scattered part). Each is judged on its own, so
    that a negative lobe of T cannot hide R's tail; channels holding less than ``tolerance`` of the channel's whole
    diffuse energy are skipped.

    Per function and channel, converged: the first grid radius r from which |total − E| stays within ``tolerance`` × total out to
    :data:`SETTLED` × r. But never past the floor: a profile's energy per unit ln r, r²|f|, falls in its tail (faster
    than r⁻² for the energy to converge), while the k-grid's wrap-around floor is flat in f and grows as r²: where the
    envelope of r²|f| (its running maximum over ``SETTLED``) last falls, the floor takes over (a profile with two
    modes rises between them and falls again after the second). Never beyond ``r_cap`` (mm); r_end is the largest
    over functions and channels. ``mismatch``: the largest
    |total − E(r_end)| / total over the functions and channels judged, the share of energy the grid did not resolve.
    """
    whole = sum(total for _, _, total in functions)
    span = int(math.ceil(math.log(SETTLED) / grid.dln))
    inside = grid.r <= r_cap
    r_end, r_begin = z_min, z_min
    judged = []
    for values, energy, total in functions:
        with np.errstate(over="ignore", invalid="ignore"):
            off = ~(np.abs(total[:, None] - energy) <= tolerance * np.abs(total)[:, None])  # NaN counts as off
        settled = _envelope(off.astype(float), span) == 0.0
        env = _envelope(np.abs(np.nan_to_num(values, nan=np.inf)) * grid.r**2, span)
        for c in np.nonzero((total != 0) & (np.abs(total) > tolerance * np.abs(whole)))[0]:
            judged.append((energy[c], float(total[c])))
            falls = np.nonzero(env[c, 1:] < env[c, :-1])[0]  # the last fall of r²|f|: beyond it only the floor
            onset = min(r_cap, float(grid.r[falls[-1] + 1]) if falls.size else r_cap)
            first = np.nonzero(settled[c] & inside)[0]
            r_end = max(r_end, min(float(grid.r[first[0]]) if first.size else r_cap, onset))
            rising = np.nonzero(np.abs(energy[c]) > tolerance * abs(total[c]))[0]
            r_begin = min(r_begin, float(grid.r[rising[0]]) if rising.size else r_begin)
    i = min(int(np.searchsorted(grid.r, r_end)), grid.r.size - 1)
    mismatch = max((abs(t - float(e[i])) / abs(t) if np.isfinite(e[i]) else math.inf for e, t in judged), default=0.0)
    return r_begin, r_end, mismatch


def single_scattering_extent(m, stack: Stack, tolerance: float) -> tuple[float, float]:
    """(r_begin, r_end) mm of a surface-source model's single scattering: inside r_begin, and beyond r_end, at most
    ``tolerance`` of its energy per channel. Found on its own scale, 10⁻⁶…60 mean free paths of the top layer (the
    once-scattered light of a film far thinner than the k-grid's first radius lies wholly inside it)."""
    top = stack.layers[0]
    sigma_t = np.array([sa + ss for sa, ss, _ in (top.scattering(c) for c in range(stack.n_channels))])
    sigma_t = sigma_t[sigma_t > 0]
    if sigma_t.size == 0:
        return math.inf, 0.0
    r = np.concatenate([[0.0], np.geomspace(1e-6 / sigma_t.max(), 60.0 / sigma_t.min(), 481)])
    ss = m.single_scattering(stack, np.maximum(r, r[1]), tolerance)
    ss[:, 0] = 0.0  # R_ss ∝ 1/r near 0, so the disk inside r[1] holds energy ∝ r[1]: negligible, counted as 0
    energy = cumulative_trapezoid(ss * 2.0 * np.pi * r, r, axis=-1, initial=0.0)
    total = energy[:, -1:]
    live = total[:, 0] > 0
    if not live.any():
        return math.inf, 0.0
    begin = [r[max(int(np.argmax(e > tolerance * t)), 1)] for e, t in zip(energy[live], total[live, 0])]
    end = [r[int(np.argmax(e >= (1.0 - tolerance) * t))] for e, t in zip(energy[live], total[live, 0])]
    return float(min(begin)), float(max(end))


def default_radii(r_end: float, z_min: float, r_start: float | None = None, n: int = 0) -> np.ndarray:
    """r = 0 plus ``n`` − 1 (default :data:`DEFAULT_RADII` − 1) radii in a geometric series from ``r_start``
    (default z_min/20) to ``r_end`` (mm)."""
    r_start = min(z_min / 20.0 if r_start is None else r_start, r_end / 100.0)
    return np.concatenate([[0.0], np.geomspace(r_start, r_end, (n or DEFAULT_RADII) - 1)])


def near_field_start(ss_at_eps: np.ndarray, R_total: np.ndarray, eps: float, tolerance: float) -> float:
    """First radius (mm) of a surface-source model's default grid: R_ss ≈ a/r near the entry point (a = ε R_ss(ε)),
    so the disk inside r₁ holds ≈ 2πa r₁ of which the trapezoid from r = 0 keeps half; r₁ is chosen so the half it
    loses, πa r₁, is below ``tolerance`` of R_total (between ε/1000 and ε)."""
    a = eps * np.maximum(ss_at_eps, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = np.where(a > 0, tolerance * R_total / (np.pi * a), eps)
    return float(np.clip(np.min(r1), 1e-3 * eps, eps))


def disk_energy(f: np.ndarray, r_mm: np.ndarray) -> np.ndarray:
    """∫ f 2πr dr over the radii (C,), trapezoid in r after sorting them (as a user integrates the profile)."""
    if r_mm.size < 2:
        return np.zeros(f.shape[0])
    order = np.argsort(r_mm)
    return trapezoid(f[:, order] * 2.0 * np.pi * r_mm[order][None, :], r_mm[order], axis=-1)


def _check_r(r_mm) -> np.ndarray:
    r = np.atleast_1d(np.asarray(r_mm, dtype=float))
    if r.ndim != 1 or not np.all(np.isfinite(r)) or np.any(r < 0):
        raise InputError(f"radii must be finite and >= 0 mm, got {r_mm!r}", where="--r-mm")
    return r


def compute_profile(
    stack: Stack,
    r_mm=None,
    *,
    model: str = "multipole",
    combine: str = "aware",
    tolerance: float = DEFAULT_TOLERANCE,
    n_radii: int = 0,
) -> Profile:
    """R(r), T(r) (1/mm²) and totals of a stack, per unit flux entering the top.

    Parameters
    ----------
    stack
        Layers top first.
    r_mm
        Radii (mm). Default: 128 radii from 0 to where the energy left outside
        falls below ``tolerance``.
    model
        ``"multipole"`` (any stack), ``"dipole"`` (one semi-infinite layer only), or
        ``"multipole-ad"``: multipole shapes rescaled to the exact adding-doubling totals
        (:mod:`.adding_doubling`; handles g and Fresnel boundaries exactly; one index for all layers);
        ``"pbd"``: photon beam diffusion solved through all layers at once plus single scattering
        (:mod:`.beam_stack`); ``"pbd-ad"``: ``pbd`` with the exact adding-doubling total, the
        difference placed in the near field; ``"transport"`` (default of the product): the radiative
        transfer equation solved per spatial frequency by discrete ordinates (eigenmodes per layer, then
        adding; :mod:`.transport`; one index for all layers), single scattering exact; its quadrature
        follows ``tolerance`` (:func:`.transport.settings_for`).
    combine
        ``"aware"`` (default) or ``"symmetric"`` (Donner & Jensen 2005 as printed); multipole models
        only (the beam models solve the layers together and need no adding equations).
    tolerance
        Target relative error of the totals; R(r) is within ~100× that where
        R(r) > 1e-6 R(0).
    n_radii
        Without ``r_mm``: how many default radii to start from (0: :data:`DEFAULT_RADII`; a bake's target uses
        more, so that one solve serves its fit).
    """
    t0 = time.perf_counter()
    m = get_model(model)
    if combine not in COMBINE_MODES:
        raise InputError(f"unknown combine mode {combine!r}; choose from {', '.join(COMBINE_MODES)}", where="--combine")
    if not (isinstance(tolerance, (int, float)) and 1e-10 <= tolerance <= 0.1):
        raise InputError(f"tolerance must be in [1e-10, 0.1], got {tolerance!r}", where="--tolerance")
    m.check(stack)
    r_req = None if r_mm is None else _check_r(r_mm)
    grid_tolerance = tolerance
    for _ in range(GRID_REFINEMENTS + 1):
        prof, mismatch = _solve(stack, r_req, m, combine, tolerance, grid_tolerance, n_radii)
        if mismatch <= RESOLVED * tolerance:
            break
        grid_tolerance /= 100.0  # a longer, finer k-grid: lowers the wrap-around floor and resolves far tails
    if mismatch > RESOLVED * tolerance:
        prof.warnings.append(f"the k-grid leaves {100 * mismatch:.2g} % of the {model} profile's energy unresolved "
                             f"(a tail or lobe beyond r = {prof.r_mm[-1]:.3g} mm): R(r) integrates to that much less "
                             "than its total")
    if grid_tolerance != tolerance:
        prof.grid["refined_to"] = grid_tolerance
    prof.warnings += m.notes(stack, tolerance)
    prof.grid.update(m.grid_info(stack, tolerance))
    prof.timing_ms = (time.perf_counter() - t0) * 1e3
    return prof


def _solve(stack: Stack, r_req: np.ndarray | None, m, combine: str, tolerance: float,
           grid_tolerance: float, n_radii: int = 0) -> tuple[Profile, float]:
    """One solve of :func:`compute_profile` on the k-grid planned for ``grid_tolerance``; also returns the share of
    the energy that grid leaves unresolved (:func:`radial_extent`)."""
    t0 = time.perf_counter()
    model = m.name
    beam = m.surface_sources
    eps = smoothing_width(stack) if beam else None
    grid = plan_grid(stack, grid_tolerance, eps)
    if beam:
        both = m.spectra(stack, np.concatenate([[0.0], grid.k]), combine, tolerance)
        blur = np.exp(-0.5 * (eps * grid.k) ** 2)[None, :]
        totals = StackSpectra(*(x[:, :1] for x in (both.R_down, both.T_down, both.R_up, both.T_up)), both.T_collimated,
                              both.R_collimated)
        spec = StackSpectra(*(x[:, 1:] * blur for x in (both.R_down, both.T_down, both.R_up, both.T_up)),
                            both.T_collimated)
    else:
        totals = m.spectra(stack, np.array([0.0]), combine, tolerance)
        spec = m.spectra(stack, grid.k, combine, tolerance)
    R_total = totals.R_down[:, 0]
    R_coll = np.zeros_like(R_total) if totals.R_collimated is None else np.asarray(totals.R_collimated, float)
    T_coll = totals.T_collimated
    T_total = totals.T_down[:, 0] + T_coll
    R_grid = inverse_hankel(spec.R_down, grid)
    T_grid = inverse_hankel(spec.T_down, grid)
    R0 = value_at_origin(spec.R_down, grid)
    T0 = value_at_origin(spec.T_down, grid)
    f = np.ones_like(R_total)
    notes: list[str] = []
    if beam:  # exact single scattering of the top layer, in r
        at_eps = lambda rows: np.array([np.interp(math.log(eps), np.log(grid.r), row) for row in rows])  # noqa: E731
        # sources reach the surface and R_ss ∝ 1/r: R(0) is reported as R(ε), the smoothing width, read off the
        # grid in ln r; the single scattering is needed only at the grid radii that reading uses
        ss = np.zeros_like(R_grid)
        j = int(np.clip(np.searchsorted(grid.r, eps), 1, grid.r.size - 1))
        ss[:, j - 1:j + 1] = m.single_scattering(stack, grid.r[j - 1:j + 1], tolerance)
        R0_ms, R0 = at_eps(R_grid), at_eps(R_grid + ss)
        R_ms_grid, R_grid = R_grid, None  # the beam models' profile is R_ms_grid + the exact ss at each radius
        T0 = at_eps(T_grid)
        ss_total = m.single_scattering_totals(stack, tolerance)
        bad = R_total + ss_total < 0  # diffusion's near-field κ correction larger than its reflectance
        if bad.any():
            R_ms_grid, R0_ms, R_total = R_ms_grid.copy(), R0_ms.copy(), R_total.copy()
            R_ms_grid[bad], R0_ms[bad], R_total[bad] = 0.0, 0.0, 0.0
            R0 = R0_ms + at_eps(ss)
            notes.append(f"the {model} diffuse reflectance is negative in {int(bad.sum())} channel(s) (diffusion fails "
                         "in these layers): reported as single scattering only")
        R_total = R_total + ss_total + R_coll
        f = energy_guard(R_total, T_total)
        if np.any(f < 1.0):
            notes.append(f"the {model} R + T exceeded 1 in {int(np.sum(f < 1.0))} channel(s): R scaled down to 1 - T "
                         f"(by up to {100 * (1 - float(f.min())):.2g} %)")
        R0, R_total, R_coll = R0 * f, R_total * f, R_coll * f
    exact = m.exact_totals(stack)
    if exact is not None:  # shapes kept, totals made exact (multipole-ad)
        R_ad, T_ad = exact
        s_r = np.divide(R_ad, R_total, out=np.zeros_like(R_ad), where=R_total > 0)
        t_diff = T_total - T_coll
        # The diffusion model's unscattered share (its thin-layer blend) can exceed the exact total through a
        # thin, dense film (it has no exit Fresnel term): the exact total bounds it, so R + T stays <= 1.
        T_coll = np.minimum(T_coll, T_ad)
        s_t = np.divide(np.maximum(T_ad - T_coll, 0.0), t_diff, out=np.zeros_like(T_ad), where=t_diff > 0)
        R0, R_total = R0 * s_r, R_ad
        if R_grid is not None:  # None for a beam model (its profile is R_ms_grid + the exact ss)
            R_grid = R_grid * s_r[:, None]
        T_grid, T0 = T_grid * s_t[:, None], T0 * s_t
        T_total = T_coll + t_diff * s_t
    z_min, l_max = _length_scales(stack)
    if beam:  # sources reach the surface: resolve the near field down to the smoothing width
        z_min = min(z_min, 20.0 * eps)
    if beam:  # the transform carries the multiply-scattered part; single scattering has its own extent (below)
        R_ms = R_ms_grid * f[:, None]
        judged_R = (R_ms, cumulative_energy(R_ms, grid, R0_ms * f), R_total - R_coll - ss_total * f)
    else:
        judged_R = (R_grid, cumulative_energy(R_grid, grid, R0), R_total - R_coll)
    functions = [judged_R, (T_grid, cumulative_energy(T_grid, grid, T0), T_total - T_coll)]
    r_begin, r_end, mismatch = radial_extent(functions, grid, tolerance, z_min, RADIAL_REACH * l_max)
    def at(r):
        """R(r), T(r) (signed) at radii r."""
        R = m.direct_profile(stack, r)
        if R is not None:
            return R, np.zeros_like(R)
        if beam:  # the diffuse part from the transform, the single scattering exactly at every radius
            return (resample(R_ms_grid * f[:, None], R0_ms * f, grid, r, clamp=False)
                    + m.single_scattering(stack, np.where(r > 0, r, eps), tolerance) * f[:, None],
                    resample(T_grid, T0, grid, r, clamp=False))
        return resample(R_grid, R0, grid, r, clamp=False), resample(T_grid, T0, grid, r, clamp=False)

    if r_req is None:
        r_start = near_field_start(at_eps(ss) * f, R_total, eps, tolerance) if beam else z_min / 20.0
        if beam:  # a film's single scattering can lie inside the k-grid's first radius: find its extent in r
            ss_begin, ss_end = single_scattering_extent(m, stack, tolerance)
            r_begin, r_end = min(r_begin, ss_begin), max(r_end, ss_end)
        r_start = min(r_start, r_begin)
        # More radii where 128 do not integrate to the total: a ringing profile (transport's ray effects in clear
        # layers) is under-sampled by a geometric series; each doubling is checked again, up to 8×.
        for n in ((n_radii or DEFAULT_RADII) * 2**i for i in range(4)):
            r_req = default_radii(r_end, z_min, r_start, n)
            R, T = at(r_req)
            scale = R_total - R_coll + disk_energy(np.maximum(-R, 0.0), r_req)
            if np.all(np.abs(disk_energy(R, r_req) - (R_total - R_coll)) <= SAMPLED * np.abs(scale) + 1e-12):
                break
    else:
        R, T = at(r_req)
    R_clamped = disk_energy(np.maximum(-R, 0.0), r_req)  # what reporting negative values as 0 adds
    T_clamped = disk_energy(np.maximum(-T, 0.0), r_req)
    R, T = np.maximum(R, 0.0), np.maximum(T, 0.0)
    warnings = notes
    for name, clamped, total in (("R", R_clamped, R_total), ("T", T_clamped, T_total)):
        if np.any(clamped > tolerance * np.maximum(total, 1e-300) + 1e-9):
            c = int(np.argmax(clamped / np.maximum(total, 1e-300)))
            warnings.append(f"{name}(r) of the {model} model is negative at some radii (up to r = {r_req[-1]:.3g} mm) "
                            f"and is reported as 0 there: the profile integrates to {name}_total + {name}_clamped "
                            f"({clamped[c]:.3g} in channel {stack.channels[c]}, {name}_total {total[c]:.3g})")
    for i, layer in enumerate(stack.layers):
        if not layer.is_semi_infinite and m.stacks_layers:
            thin = layer.thickness_mm * layer.sigma_t_reduced < 1.25
            if thin.any():
                labels = [stack.channels[c] for c in np.nonzero(thin)[0]]
                warnings.append(
                    f"layer {i + 1} ('{layer.name}') is thinner than 1.25 transport mean free paths in "
                    f"{len(labels)} channel(s) ({', '.join(labels[:5])}{'…' if len(labels) > 5 else ''}): "
                    "blended towards a transparent layer (see README, thin layers)"
                )
    return Profile(
        channels=list(stack.channels),
        r_mm=r_req,
        R=R,
        T=T,
        R_total=R_total,
        T_total=T_total,
        T_collimated=T_coll,
        R_collimated=R_coll,
        R_clamped=R_clamped,
        T_clamped=T_clamped,
        model=model,
        combine=combine,
        tolerance=float(tolerance),
        timing_ms=(time.perf_counter() - t0) * 1e3,
        grid={"k_min": float(grid.k[0]), "k_max": float(grid.k[-1]), "n_k": int(grid.k.size)},
        warnings=warnings,
    ), mismatch
