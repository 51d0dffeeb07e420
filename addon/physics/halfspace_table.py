"""Operators of a semi-infinite layer read from a table in (albedo, k/σt) instead of one eigen-decomposition each.

A half-space's reflection operator R and beam response u (:func:`.transport.layer_slabs`, real basis) do not
depend on its extinction σt by itself: the generator scales as σt [M⁻¹ − ω S + κ J] with ω = σs/σt and κ = k/σt, so
for a given quadrature and phase function R and u are functions of (ω, κ) alone. For the product's default skin
(the directions, critical cosine and Henyey–Greenstein g of :data:`TABLE_KEYS`), the dermis of every profile is
such a half-space at ~30 frequencies per wavelength, and the epidermis, a finite slab, is built from its own
medium's half-space R and u (:func:`.discrete_ordinates.slab_from_halfspace`): every eigenproblem of a profile's 4 × 6
solve. The totals' azimuth-averaged solve (24 directions at k = 0) reads its half-spaces from a 1-D table of its own in
x (:func:`azimuthal_table`: 48 nodes per decade, made in memory in ~0.1 s; within 1e-7 of direct solves), so a
profile of the default skin solves no eigenproblem at all. This module tabulates R, u on a
lattice in x = ln((1 − ω)/ω) (logarithmic towards ω → 1, where R ≈ 1 − c √(1 − ω), and towards ω → 0) and
y = ln κ (the spectra's own variable), generated on first use from the same solver (:func:`_generate`: 14 700
half-spaces, 3–8 s on 2 cores), kept on disk in the user cache (:func:`cache_dir`, 19 MB), and interpolated by
cubic Lagrange polynomials in both variables (4 × 4 nodes). R is kept as one triangle: reciprocity makes the
balanced Z = B R B⁻¹ (B = diag(√(μw)) in the real basis) mirror-symmetric, Zᵀ = S Z S (S the mirror signs x → −x;
measured 2.6e-11 from symmetric on direct solves), so N(N + 1)/2 of its N² entries carry it (:func:`pack`), and
a lookup gathers half the bytes (the lookup is memory-bound: 0.6–0.7× the time).

Measured against direct solves at 3000 random (ω, κ), ω from 0.3 to 1 − 10⁻⁶, κ from 10⁻⁵ to 10³: R within
2.3e-5 and u within 3.1e-5 of their largest entry at 12 nodes per decade of (1 − ω)/ω and 24 per decade of κ
(8 × 16, the first lattice: 7.3e-5 / 1.5e-4, enough for the dermis, whose error the epidermis above it damps, but
its epidermis profiles were 1e-3 off in the far tail; 12 × 24: ≤ 2.1e-4 in RGB wherever R(r) is above 10⁻⁴ of
R(0.05 mm), 1.2e-5 at 0.05 mm; 16 × 32, 61 MB: 5e-5). The totals, from the azimuth-averaged solve and its 1-D
table, move by less than 1e-7. Elements outside the range (ω < 0.3, κ > 10³) are solved directly; below κ = 10⁻⁴ the operators are
blended linearly with their κ = 0 values (a row of its own).
"""

from __future__ import annotations

import hashlib
import math
import os
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

from .lagrange import cubic_weights

#: (N_μ, N_φ, critical cosines of the faces, g) for which a half-space table is kept: the default setting
#: (transport.SETTINGS' first row) under the default skin's face (η 1.4 against air) with its g = 0.8.
TABLE_KEYS = {(4, 6, (round(math.sqrt(1.0 - 1.0 / (1.4 * 1.4)), 12),), 0.8)}
#: Off: every half-space is solved directly (the tests' second method, the bench's comparison).
ENABLED = True
#: Lattice: nodes per decade of (1 − ω)/ω and of κ, and the range covered (three extra nodes each side).
OMEGA_PER_DECADE, KAPPA_PER_DECADE = 12, 24
OMEGA_RANGE = (0.3, 1.0 - 1e-6)
KAPPA_RANGE = (1e-4, 1e3)
#: Bumped whenever the solver, the lattice or the layout changes, so an old cache file is never read (2: R kept as
#: the packed triangle of :func:`pack`).
FORMAT = 2

_TABLES: dict = {}
_LOCK = threading.Lock()
_DIR: list = [None]
#: Called with the cache file's path just before a table is generated (a few seconds, once per machine): the CLI
#: prints a notice, so a first profile that takes seconds longer says why.
ON_GENERATE: list = []


def set_cache_dir(path) -> None:
    """Keep the tables in ``path`` (the Blender extension's user directory, set at register); None: the default."""
    _DIR[0] = None if path is None else Path(path)


def cache_dir() -> Path:
    """Where the tables are kept: :func:`set_cache_dir`'s folder, else ``$MULTILAYER_SKIN_CACHE``, else the
    platform's user cache folder."""
    if _DIR[0] is not None:
        return _DIR[0]
    if os.environ.get("MULTILAYER_SKIN_CACHE"):
        return Path(os.environ["MULTILAYER_SKIN_CACHE"])
    if os.name == "nt":
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "multilayer_skin"


def _axes() -> tuple[np.ndarray, np.ndarray]:
    """Lattice nodes: x = ln((1 − ω)/ω) increasing (ω from 1 − 10⁻⁶ down to 0.3) and y = ln κ."""
    dx, dy = math.log(10) / OMEGA_PER_DECADE, math.log(10) / KAPPA_PER_DECADE
    x_lo, x_hi = (math.log((1 - w) / w) for w in (OMEGA_RANGE[1], OMEGA_RANGE[0]))
    y_lo, y_hi = (math.log(k) for k in KAPPA_RANGE)
    x = x_lo + dx * np.arange(-3, math.ceil((x_hi - x_lo) / dx) + 4)
    y = y_lo + dy * np.arange(-3, math.ceil((y_hi - y_lo) / dy) + 4)
    return x, y


def pack(R: np.ndarray, balance: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """The upper triangle (…, N(N + 1)/2), row by row, of Z = B R B⁻¹ (B = diag(``balance``): √(μw) per real-basis
    direction), averaged with its mirror image S Zᵀ S (S = diag(``mirror``), the signs ±1 of x → −x): by
    reciprocity the two are equal, so the triangle is all of R (:func:`unpack`)."""
    N = R.shape[-1]
    Z = balance[:, None] * R / balance[None, :]
    Z = 0.5 * (Z + np.outer(mirror, mirror) * np.swapaxes(Z, -1, -2))
    rows, cols = np.triu_indices(N)
    return Z[..., rows, cols]


def unpack(P: np.ndarray, balance: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """R (E, N, N) from the triangles P (E, N(N + 1)/2) that :func:`pack` keeps."""
    N = balance.size
    rows, cols = np.triu_indices(N)
    R = np.empty((P.shape[0], N, N))
    R[:, rows, cols] = P
    R[:, cols, rows] = P * (mirror[rows] * mirror[cols])
    R *= (1.0 / balance)[None, :, None] * balance[None, None, :]
    return R


def _generate(solve) -> dict:
    """Z (X, Y, N(N + 1)/2: R as :func:`pack` keeps it) and u (X, Y, N) on the lattice, R0 (X, N, N) and u0 (X, N)
    at κ = 0, from ``solve(ω, κ)`` → (R, u) of half-spaces at σt = 1 (the transport solver itself, whose
    ``balance`` and ``mirror`` attributes pack R; stored float32: 6e-8 relative, 1.2e-7 of R's largest entry after
    the balance, far below the interpolation's error), and the balance and mirror signs themselves."""
    x, y = _axes()
    X, Y = np.meshgrid(x, y, indexing="ij")
    R, u = solve((1.0 / (1.0 + np.exp(X))).ravel(), np.exp(Y).ravel())
    R0, u0 = solve(1.0 / (1.0 + np.exp(x)), np.zeros(x.size))
    N = u.shape[-1]
    return {"Z": pack(R, solve.balance, solve.mirror).reshape(x.size, y.size, -1).astype(np.float32),
            "u": u.reshape(x.size, y.size, N).astype(np.float32),
            "R0": R0.astype(np.float32), "u0": u0.astype(np.float32),
            "balance": np.asarray(solve.balance, dtype=float), "mirror": np.asarray(solve.mirror, dtype=float)}


def _tag(value) -> str:
    return hashlib.sha1(repr(value).encode()).hexdigest()[:12]


def _file_for(key) -> Path:
    """halfspace_<key>_<lattice and format>.npz in the cache folder."""
    lattice = (FORMAT, OMEGA_PER_DECADE, KAPPA_PER_DECADE, OMEGA_RANGE, KAPPA_RANGE)
    return cache_dir() / f"halfspace_{_tag(key)}_{_tag(lattice)}.npz"


def _stale_files(path: Path) -> list[Path]:
    """The cache's other files of the same key (another lattice or format) and those of the first format
    (``halfspace_<16 hex>.npz``): what a new table replaces."""
    key_part = path.name.split("_")[1]
    return [p for p in path.parent.glob("halfspace_*.npz") if p != path
            and (p.name.startswith(f"halfspace_{key_part}_") or len(p.stem) == len("halfspace_") + 16)]


def table(key, solve) -> dict | None:
    """The table of ``key`` (from memory, the cache file, or generated with ``solve`` — :func:`_generate` — and
    saved); None for a key without one."""
    if not ENABLED or key not in TABLE_KEYS:
        return None
    with _LOCK:
        if key in _TABLES:
            return _TABLES[key]
        path = _file_for(key)
        data = None
        try:
            with np.load(path) as f:
                data = {name: f[name] for name in ("Z", "u", "R0", "u0", "balance", "mirror")}
        except (OSError, KeyError, ValueError, EOFError):
            pass
        if data is None or not _agrees(data, solve):
            for hook in ON_GENERATE:
                hook(path)
            data = _generate(solve)
            _save(path, data)
        _TABLES[key] = data
        return data


#: Nodes per decade of (1 − ω)/ω of the azimuth-averaged tables (:func:`azimuthal_table`).
AZIMUTHAL_PER_DECADE = 48


def azimuthal_table(key, solve) -> dict | None:
    """The azimuth-averaged (N_φ = 0, k = 0: the totals' solve) half-spaces of ``key`` = (N_μ, 0, critical cosines,
    g), for the faces and g of a :data:`TABLE_KEYS` key: R and u on :data:`AZIMUTHAL_PER_DECADE` nodes per decade of
    x = ln((1 − ω)/ω) over :data:`OMEGA_RANGE` (three extra each side), from ``solve(ω, κ)``, made in memory on
    first use (~300 half-spaces, 0.1–0.3 s) and kept for the process; None for other keys."""
    n_mu, n_phi, mu_c, g = key
    if not ENABLED or n_phi != 0 or not any(k[2] == mu_c and k[3] == g for k in TABLE_KEYS):
        return None
    with _LOCK:
        if key not in _TABLES:
            dx = math.log(10) / AZIMUTHAL_PER_DECADE
            x_lo, x_hi = (math.log((1 - w) / w) for w in (OMEGA_RANGE[1], OMEGA_RANGE[0]))
            x = x_lo + dx * np.arange(-3, math.ceil((x_hi - x_lo) / dx) + 4)
            R, u = solve(1.0 / (1.0 + np.exp(x)), np.zeros(x.size))
            _TABLES[key] = {"x0": float(x[0]), "dx": dx, "R": R, "u": u}
        return _TABLES[key]


def _azimuthal_lookup(tab: dict, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, u) of :func:`azimuthal_table` at albedos ω (in :data:`OMEGA_RANGE`): cubic in x."""
    fx = (np.log((1.0 - omega) / omega) - tab["x0"]) / tab["dx"]
    ix = np.floor(fx).astype(np.intp)
    w = cubic_weights(fx - ix)
    rows = ix[:, None] - 1 + np.arange(4)[None, :]
    return (np.einsum("ea,eaij->eij", w, tab["R"][rows]), np.einsum("ea,eai->ei", w, tab["u"][rows]))


def _agrees(data: dict, solve) -> bool:
    """Whether a table read from disk has this lattice's shape and, at three of its nodes solved afresh, the
    current solver's values (within float32 rounding): a file from another lattice or an older solver is
    regenerated, not trusted."""
    x, y = _axes()
    if data["Z"].shape[:2] != (x.size, y.size) or data["R0"].shape[0] != x.size or not (
            np.allclose(data["balance"], solve.balance, rtol=1e-12, atol=0)
            and np.array_equal(data["mirror"], solve.mirror)):  # (the balance to round-off: another BLAS's last bit)
        return False
    nodes = [(x.size // 2, y.size // 2), (3, y.size - 4), (x.size - 4, 3)]
    ix, iy = (np.array(v) for v in zip(*nodes))
    R, u = solve(1.0 / (1.0 + np.exp(x[ix])), np.exp(y[iy]))
    scale = max(float(np.abs(R).max()), float(np.abs(u).max()))
    return bool(np.allclose(unpack(data["Z"][ix, iy].astype(float), data["balance"], data["mirror"]), R, rtol=0,
                            atol=1e-6 * scale)
                and np.allclose(data["u"][ix, iy], u, rtol=0, atol=1e-6 * scale))


def _save(path: Path, data) -> None:
    """Write the table atomically (a temporary file renamed); a cache that cannot be written is skipped."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **data)
        os.replace(tmp, path)
        for old in _stale_files(path):
            old.unlink(missing_ok=True)
    except OSError:
        pass


def clear_memory() -> None:
    """Forget the tables held in memory (the files stay)."""
    with _LOCK:
        _TABLES.clear()


def covered(omega: np.ndarray, kappa: np.ndarray) -> np.ndarray:
    """Which elements the table answers (ω and κ in range, κ = 0 included)."""
    return (omega >= OMEGA_RANGE[0]) & (omega <= OMEGA_RANGE[1]) & (kappa >= 0.0) & (kappa <= KAPPA_RANGE[1])


def lookup(tab: dict, omega: np.ndarray, kappa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R (E, N, N), u (E, N)) of half-spaces of albedo ω and k/σt = κ (all :func:`covered`) from the table ``tab``
    (:func:`table`): cubic in both variables; below the first κ node, linear between κ = 0 and it (each entry is
    even or odd in κ, so that is exact to O(κ₀²) = 10⁻⁸). The 16 nodes of each element are gathered at once (R's
    packed triangles, :func:`pack`) and weighted by one batched product in the table's float32 (rounding ~5e-8,
    the table's own; ~3× faster than sixteen float64 passes), then unpacked."""
    if "x0" in tab:  # an azimuth-averaged table (κ = 0 only)
        return _azimuthal_lookup(tab, omega)
    x, y = _axes()
    fx = (np.log((1.0 - omega) / omega) - x[0]) / (x[1] - x[0])
    ix = np.floor(fx).astype(np.intp)
    wx = cubic_weights(fx - ix)
    low = kappa < KAPPA_RANGE[0]
    fy = (np.log(np.where(low, KAPPA_RANGE[0], kappa)) - y[0]) / (y[1] - y[0])
    iy = np.where(low, 4, np.floor(fy).astype(np.intp))  # the first κ node in range is y[3]
    wy = np.where(low[:, None], np.array([0.0, 1.0, 0.0, 0.0]), cubic_weights(fy - iy))
    E, N = omega.size, tab["u"].shape[2]
    rows = ix[:, None, None] - 1 + np.arange(4)[None, :, None]
    cols = iy[:, None, None] - 1 + np.arange(4)[None, None, :]
    w = (wx[:, :, None] * wy[:, None, :]).reshape(E, 1, 16).astype(np.float32)
    Z = tab["Z"]
    R = unpack((w @ Z[rows, cols].reshape(E, 16, Z.shape[-1]))[:, 0].astype(float), tab["balance"], tab["mirror"])
    u = (w @ tab["u"][rows, cols].reshape(E, 16, N))[:, 0].astype(float)
    if low.any():  # blend towards κ = 0: t = κ/κ₀
        t = kappa[low] / KAPPA_RANGE[0]
        R0 = sum(wx[low, a, None, None] * tab["R0"][ix[low] - 1 + a] for a in range(4))
        u0 = sum(wx[low, a, None] * tab["u0"][ix[low] - 1 + a] for a in range(4))
        R[low] = t[:, None, None] * R[low] + (1.0 - t)[:, None, None] * R0
        u[low] = t[:, None] * u[low] + (1.0 - t)[:, None] * u0
    return R, u
