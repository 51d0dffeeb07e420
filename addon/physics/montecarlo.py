"""Layered-medium photon Monte Carlo reference (the physics of MCML), JIT-compiled with numba.

Pencil beam at normal incidence on the top face; per layer σa, σs, g
(Henyey–Greenstein), thickness, index; Fresnel reflection/refraction chosen
stochastically at every interface, internal ones included, and a rough (GGX
microfacet) top face where the stack has a roughness; implicit capture
with Russian roulette. Specular reflection at entry is reported separately and
profiles are normalised **per unit flux entering** the top face, like the
diffusion profiles. Radial bins are scored with independent batches so each
bin gets a standard error. Seeded per batch: results do not depend on the
thread count.

Why numba: the walk is a branchy scalar loop (boundary crossings, roulette)
that numpy cannot vectorise without masking most lanes; numba compiles it to
native code (~10–20 M interactions/s/core here) and runs batches in parallel.

References
----------
- Wang, Jacques & Zheng (1995), "MCML — Monte Carlo modeling of light
  transport in multi-layered tissues", Comput. Methods Programs Biomed. 47.
- Prahl, Keijzer, Jacques & Welch (1989), "A Monte Carlo model of light
  propagation in tissue" (HG sampling, roulette).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .layers import Stack

try:  # numba is a hard dependency of the reference only
    import numba
except ImportError:  # pragma: no cover - reported when the reference is used
    numba = None

#: Weight below which Russian roulette is played (survival chance 1/10).
ROULETTE_WEIGHT, ROULETTE_CHANCE = 1e-4, 0.1


def _kernel():
    if numba is None:
        raise InputError("the Monte Carlo reference needs numba (pip install numba)", where="reference")
    return _simulate


def _build():
    if numba is None:
        return None

    @numba.njit(cache=True, fastmath=False)
    def fresnel(n_i, n_t, cos_i):
        """Unpolarised Fresnel reflectance and transmitted cosine (MCML RFresnel)."""
        if n_i == n_t:
            return 0.0, cos_i
        sin_i = math.sqrt(max(0.0, 1.0 - cos_i * cos_i))
        sin_t = n_i / n_t * sin_i
        if sin_t >= 1.0:
            return 1.0, 0.0
        cos_t = math.sqrt(1.0 - sin_t * sin_t)
        if cos_i > 1.0 - 1e-12:
            r = (n_t - n_i) / (n_t + n_i)
            return r * r, cos_t
        cap = cos_i * cos_t - sin_i * sin_t  # cos(i + t)
        cam = cos_i * cos_t + sin_i * sin_t  # cos(i − t)
        sap = sin_i * cos_t + cos_i * sin_t  # sin(i + t)
        sam = sin_i * cos_t - cos_i * sin_t  # sin(i − t)
        return 0.5 * sam * sam * (cam * cam + cap * cap) / (sap * sap * cam * cam), cos_t

    @numba.njit(cache=True)
    def smith_lambda(c, alpha):
        """GGX Smith Λ of a direction at cosine c to the normal."""
        c2 = max(c * c, 1e-24)
        return 0.5 * (-1.0 + math.sqrt(1.0 + alpha * alpha * (1.0 - c2) / c2))

    @numba.njit(cache=True)
    def rough_top(ux, uy, uz, n_i, n_t, alpha):
        """A photon inside (uz < 0) meets the rough top face: :func:`facet_event` in the medium's frame (+z into
        it). Returns (ux, uy, uz, escaped)."""
        wx, wy, wz, through = facet_event(-ux, -uy, -uz, n_i, n_t, alpha)
        if wx == 0.0 and wy == 0.0 and wz == 0.0:  # no outcome kept in 256 draws: mirror reflection
            return ux, uy, -uz, False
        return wx, wy, wz, through

    @numba.njit(cache=True)
    def facet_event(ox, oy, oz, n_i, n_t, alpha):
        """Light arriving from direction ``o`` (pointing back to where it comes from, oz > 0: the surface normal
        is +z on its side, index n_i; n_t beyond) at a rough face (GGX α, microfacet normals from the
        distribution of visible normals, Heitz 2018): reflected or refracted at one facet by its Fresnel factor,
        the outcome kept with probability G₂/G₁ (height-correlated Smith), else drawn again — what the surface does
        with the light it does not lose to shadowing. Returns (wx, wy, wz, refracted), the new direction of travel
        (wz > 0 reflected, < 0 refracted); all 0 if no outcome was kept in 256 draws."""
        lam_o = smith_lambda(oz, alpha)
        for _ in range(256):
            vx, vy, vz = alpha * ox, alpha * oy, oz
            inv = 1.0 / math.sqrt(vx * vx + vy * vy + vz * vz)
            vx, vy, vz = vx * inv, vy * inv, vz * inv
            lensq = vx * vx + vy * vy
            if lensq > 0.0:
                il = 1.0 / math.sqrt(lensq)
                t1x, t1y, t1z = -vy * il, vx * il, 0.0
            else:
                t1x, t1y, t1z = 1.0, 0.0, 0.0
            t2x, t2y, t2z = vy * t1z - vz * t1y, vz * t1x - vx * t1z, vx * t1y - vy * t1x
            rr = math.sqrt(np.random.random())
            ph = 2.0 * math.pi * np.random.random()
            p1, p2 = rr * math.cos(ph), rr * math.sin(ph)
            sh = 0.5 * (1.0 + vz)
            p2 = (1.0 - sh) * math.sqrt(max(0.0, 1.0 - p1 * p1)) + sh * p2
            p3 = math.sqrt(max(0.0, 1.0 - p1 * p1 - p2 * p2))
            hx = alpha * (p1 * t1x + p2 * t2x + p3 * vx)
            hy = alpha * (p1 * t1y + p2 * t2y + p3 * vy)
            hz = max(1e-7, p1 * t1z + p2 * t2z + p3 * vz)
            inv = 1.0 / math.sqrt(hx * hx + hy * hy + hz * hz)
            hx, hy, hz = hx * inv, hy * inv, hz * inv
            c = ox * hx + oy * hy + oz * hz
            if c <= 0.0:
                continue
            refl, cos_t = fresnel(n_i, n_t, c)
            if np.random.random() < refl:
                wx, wy, wz = 2.0 * c * hx - ox, 2.0 * c * hy - oy, 2.0 * c * hz - oz
                if wz <= 0.0:
                    continue
                through = False
            else:
                rel = n_i / n_t
                a = rel * c - cos_t
                wx, wy, wz = -rel * ox + a * hx, -rel * oy + a * hy, -rel * oz + a * hz
                if wz >= 0.0:
                    continue
                through = True
            if np.random.random() * (1.0 + lam_o + smith_lambda(abs(wz), alpha)) < 1.0 + lam_o:
                return wx, wy, wz, through
        return 0.0, 0.0, 0.0, False

    @numba.njit(cache=True)
    def enter(sin_in, n_out, n_in, alpha):
        """Direction in the medium (+z into it) of a photon of the beam that arrives from outside at sin θ =
        ``sin_in`` in the x–z plane and enters: Snell through a smooth face; through a rough one, the refracted
        outcome of :func:`facet_event` (the reflected ones are the surface's specular share, drawn again)."""
        if alpha > 0.0:
            cos_in = math.sqrt(max(0.0, 1.0 - sin_in * sin_in))
            for _ in range(4096):  # the face's frame is the outside's: +z up, so the arriving light's o is (−sin, 0, cos)
                wx, wy, wz, through = facet_event(-sin_in, 0.0, cos_in, n_out, n_in, alpha)
                if through:
                    return wx, wy, -wz
        st = n_out / n_in * sin_in  # Snell (a smooth face; a rough one that let nothing through in 4096 draws)
        return st, 0.0, math.sqrt(max(0.0, 1.0 - st * st))

    @numba.njit(cache=True, parallel=True)
    def simulate(n_photons, n_batches, seed, z_top, z_bot, mua, mus, g, n, n_above, n_below, edges, alpha_top,
                 sin_in):
        n_layers = mua.size
        n_bins = edges.size - 1
        R = np.zeros((n_batches, n_bins))
        T = np.zeros((n_batches, n_bins))
        tot = np.zeros((n_batches, 4))  # R diffuse, T diffuse, T unscattered, absorbed
        per = n_photons // n_batches
        r_sp = ((n[0] - n_above) / (n[0] + n_above)) ** 2
        for b in numba.prange(n_batches):
            np.random.seed(seed * 1000003 + b)
            for _ in range(per):
                w = 1.0  # per entering photon; specular handled analytically
                x = 0.0
                y = 0.0
                z = 0.0
                ux = 0.0
                uy = 0.0
                uz = 1.0
                if sin_in > 0.0:  # an oblique beam: the direction it enters with
                    ux, uy, uz = enter(sin_in, n_above, n[0], alpha_top)
                layer = 0
                scattered = False
                while True:
                    mut = mua[layer] + mus[layer]
                    s = -math.log(1.0 - np.random.random()) / mut
                    # move, crossing boundaries as needed
                    escaped = False
                    while True:
                        if uz > 0.0:
                            db = (z_bot[layer] - z) / uz
                        elif uz < 0.0:
                            db = (z_top[layer] - z) / uz
                        else:
                            db = math.inf
                        if s < db:
                            x += s * ux
                            y += s * uy
                            z += s * uz
                            break
                        x += db * ux
                        y += db * uy
                        z = z_bot[layer] if uz > 0.0 else z_top[layer]
                        s_left = (s - db) * mut
                        nxt = layer + 1 if uz > 0.0 else layer - 1
                        n_t = n_below if nxt >= n_layers else (n_above if nxt < 0 else n[nxt])
                        if nxt < 0 and alpha_top > 0.0:  # the rough top face: reflected in, or out
                            ux, uy, uz, through = rough_top(ux, uy, uz, n[layer], n_t, alpha_top)
                        else:
                            refl, cos_t = fresnel(n[layer], n_t, abs(uz))
                            through = np.random.random() >= refl
                            if through:
                                ratio = n[layer] / n_t
                                ux *= ratio
                                uy *= ratio
                                uz = cos_t if uz > 0.0 else -cos_t
                            else:
                                uz = -uz
                        if through:
                            if nxt < 0 or nxt >= n_layers:
                                r = math.sqrt(x * x + y * y)
                                k = np.searchsorted(edges, r, side="right") - 1
                                if nxt < 0:
                                    tot[b, 0] += w
                                    if 0 <= k < n_bins:
                                        R[b, k] += w
                                elif not scattered:
                                    tot[b, 2] += w
                                else:
                                    tot[b, 1] += w
                                    if 0 <= k < n_bins:
                                        T[b, k] += w
                                escaped = True
                                break
                            layer = nxt
                        mut = mua[layer] + mus[layer]
                        s = s_left / mut
                    if escaped:
                        break
                    # interaction: absorb part of the weight, scatter the rest
                    dw = w * mua[layer] / mut
                    w -= dw
                    tot[b, 3] += dw
                    scattered = True
                    gg = g[layer]
                    xi = np.random.random()
                    if gg == 0.0:
                        ct = 2.0 * xi - 1.0
                    else:
                        tmp = (1.0 - gg * gg) / (1.0 - gg + 2.0 * gg * xi)
                        ct = (1.0 + gg * gg - tmp * tmp) / (2.0 * gg)
                        ct = min(1.0, max(-1.0, ct))
                    st = math.sqrt(max(0.0, 1.0 - ct * ct))
                    phi = 2.0 * math.pi * np.random.random()
                    cp = math.cos(phi)
                    sp = math.sin(phi)
                    if abs(uz) > 0.99999:
                        ux = st * cp
                        uy = st * sp
                        uz = ct if uz > 0.0 else -ct
                    else:
                        tmp = math.sqrt(1.0 - uz * uz)
                        nux = st * (ux * uz * cp - uy * sp) / tmp + ux * ct
                        nuy = st * (uy * uz * cp + ux * sp) / tmp + uy * ct
                        uz = -st * cp * tmp + uz * ct
                        ux = nux
                        uy = nuy
                    if w < ROULETTE_WEIGHT:
                        if np.random.random() < ROULETTE_CHANCE:
                            w /= ROULETTE_CHANCE
                        else:
                            tot[b, 3] += 0.0
                            break
        return R, T, tot, per, r_sp

    return simulate


_simulate = _build()


@dataclass
class Reference:
    """Monte Carlo result; same units and normalisation as :class:`profile.Profile`, plus standard errors."""

    channels: list[str]
    r_mm: np.ndarray
    R: np.ndarray
    T: np.ndarray
    R_se: np.ndarray
    T_se: np.ndarray
    R_total: np.ndarray
    T_total: np.ndarray
    R_total_se: np.ndarray
    T_total_se: np.ndarray
    T_collimated: np.ndarray
    R_specular: float
    photons: int | list[int]  # per channel where the channels got different counts
    seed: int
    timing_ms: float
    bin_edges_mm: np.ndarray  # (Nr, 2) inner, outer radius of each annulus
    notes: list[str]

    def to_json(self) -> dict:
        return {
            "channels": self.channels,
            "r_mm": self.r_mm.tolist(),
            "R": self.R.tolist(),
            "T": self.T.tolist(),
            "R_se": self.R_se.tolist(),
            "T_se": self.T_se.tolist(),
            "R_total": self.R_total.tolist(),
            "T_total": self.T_total.tolist(),
            "R_total_se": self.R_total_se.tolist(),
            "T_total_se": self.T_total_se.tolist(),
            "T_collimated": self.T_collimated.tolist(),
            "R_specular": self.R_specular,
            "photons": self.photons,
            "seed": self.seed,
            "model": "monte-carlo",
            "combine": "exact",
            "timing_ms": self.timing_ms,
            "bin_edges_mm": self.bin_edges_mm.tolist(),
            "notes": self.notes,
        }


#: Half-width of a radial bin relative to its radius (bins are narrow so a bin mean ≈ the value at r).
BIN_HALF_WIDTH = 0.05


def bin_edges(r_mm) -> tuple[np.ndarray, np.ndarray]:
    """Annuli [r − h, r + h] around each radius, h = min(5 % of r, half the gap to a neighbour).

    r = 0 gets a disk of radius min(half the gap, 5 % of the next radius). Returns
    (inner, outer) edges in mm; the kernel scores them as the even bins of the
    interleaved edge list (gaps between annuli are not scored).
    """
    r = np.asarray(r_mm, dtype=float)
    if r.size == 0 or not np.all(np.isfinite(r)) or np.any(np.diff(r) <= 0) or r[0] < 0:
        raise InputError("radii must be finite, increasing and >= 0", where="--r-mm")
    gaps = np.diff(r)
    half = np.full(r.size, np.inf)
    half[:-1] = np.minimum(half[:-1], gaps / 2)
    half[1:] = np.minimum(half[1:], gaps / 2)
    scale = np.where(r > 0, r, r[1] if r.size > 1 else 0.01)
    half = np.minimum(half, BIN_HALF_WIDTH * scale)
    inner = np.where(r > 0, r - half, 0.0)
    return inner, r + half


def simulate_stack(stack: Stack, photons, r_mm, seed: int = 1, batches: int = 16,
                   incidence_deg: float = 0.0) -> Reference:
    """Run the reference for every channel of ``stack`` and return binned profiles with standard errors.
    ``photons``: per channel, or one count per channel (a list). ``incidence_deg``: the beam's angle from the
    normal outside (0: normal incidence); ``R_specular`` is then what the face reflects of it and the profiles stay
    per unit flux entering (r measured from the entry point).

    Layers given only as σs′ are simulated with g = 0 and σs = σs′ (similarity equivalent).
    """
    kernel = _kernel()
    per_channel = [photons] * stack.n_channels if isinstance(photons, int) else list(photons)
    if len(per_channel) != stack.n_channels or not all(
            isinstance(p, int) and not isinstance(p, bool) and p >= batches for p in per_channel):
        raise InputError(f"photons must be an integer >= {batches} (or one per channel), got {photons!r}",
                         where="--photons")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**62:
        raise InputError(f"seed must be an integer in [0, 2^62), got {seed!r}", where="--seed")
    if isinstance(incidence_deg, bool) or not (isinstance(incidence_deg, (int, float))
                                                and 0.0 <= incidence_deg < 90.0):
        raise InputError(f"must be an angle in [0, 90) degrees, got {incidence_deg!r}", where="incidence")
    t0 = time.perf_counter()
    r = np.asarray(r_mm, dtype=float)
    inner, outer = bin_edges(r)
    edges = np.ravel(np.column_stack([inner, outer]))
    area = np.pi * (outer**2 - inner**2)
    L = stack.layers
    z_bot = np.cumsum([layer.thickness_mm for layer in L])
    z_top = np.concatenate([[0.0], z_bot[:-1]])
    n = np.array([layer.eta for layer in L])
    notes = []
    specular = None  # what the face reflects of the beam, where it is not the smooth normal-incidence value
    if stack.roughness > 0 or incidence_deg > 0:
        from .fresnel import rough_dielectric_reflectance

        specular = rough_dielectric_reflectance(L[0].eta / stack.outside_eta, stack.roughness,
                                                math.cos(math.radians(incidence_deg)))
    if any(layer.g is None for layer in L):
        notes.append("layers given with sigma_s_reduced only are simulated with g = 0 (sigma_s = sigma_s_reduced)")
    C = stack.n_channels
    out = {k: np.zeros((C, r.size)) for k in ("R", "T", "R_se", "T_se")}
    tot = {k: np.zeros(C) for k in ("R_total", "T_total", "R_total_se", "T_total_se", "T_collimated")}
    r_sp = 0.0
    used = []
    for c in range(C):
        g = np.array([0.0 if layer.g is None else layer.g[c] for layer in L])
        mus = np.array([layer.sigma_s_reduced[c] / (1.0 - gi) for layer, gi in zip(L, g)])
        mua = np.array([layer.sigma_a[c] for layer in L])
        Rb, Tb, tb, per, r_sp = kernel(per_channel[c], batches, seed + 7919 * c, z_top, z_bot, mua, mus, g, n,
                                       stack.outside_eta, stack.below_eta, edges, stack.roughness**2,
                                       math.sin(math.radians(incidence_deg)))
        used.append(per * batches)
        for key, arr in (("R", Rb), ("T", Tb)):
            dens = arr[:, 0::2] / per / area  # per batch, per entering photon, 1/mm²
            out[key][c] = dens.mean(axis=0)
            out[key + "_se"][c] = dens.std(axis=0, ddof=1) / math.sqrt(batches)
        frac = tb / per
        tot["R_total"][c] = frac[:, 0].mean()
        tot["R_total_se"][c] = frac[:, 0].std(ddof=1) / math.sqrt(batches)
        tot["T_total"][c] = (frac[:, 1] + frac[:, 2]).mean()
        tot["T_total_se"][c] = (frac[:, 1] + frac[:, 2]).std(ddof=1) / math.sqrt(batches)
        tot["T_collimated"][c] = frac[:, 2].mean()
    return Reference(list(stack.channels), r, out["R"], out["T"], out["R_se"], out["T_se"], tot["R_total"],
                     tot["T_total"], tot["R_total_se"], tot["T_total_se"], tot["T_collimated"],
                     float(r_sp if specular is None else specular),
                     used[0] if len(set(used)) == 1 else used,
                     seed, (time.perf_counter() - t0) * 1e3, np.column_stack([inner, outer]), notes)
