"""Physical skin parameters → a two-layer optical stack per wavelength.

Donner & Jensen (2006) two-layer model (physics.md §4.1): an epidermis whose
absorption is melanin (eu-/pheomelanin blend) over baseline tissue, over a
dermis whose absorption is blood (oxy/deoxy blend) over baseline tissue.
Reduced scattering follows a Mie + Rayleigh law; the dermis scatters at half
the epidermis's rate (``dermis_scattering_scale``), as in pbrt-v2-skin and
RISE (not confirmed in the primary text).

Beyond that model, optional chromophores (all 0 by default, which is the model above): β-carotene in the
epidermis and the blood, bilirubin in the blood, and a dermal μs′ = a(λ/500 nm)^−b from Jacques (2013).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from ..errors import InputError
from ..physics.layers import Layer, Stack
from . import chromophores as chrom

#: (min, max, unit, help) of every parameter; used by validation, CLI help and the README.
PARAMETER_RANGES: dict[str, tuple[float, float, str, str]] = {
    "melanin": (0.0, 0.5, "fraction", "epidermal melanin volume fraction C_m"),
    "melanin_blend": (0.0, 1.0, "fraction", "eumelanin share β_m of the melanin (rest pheomelanin)"),
    "hemoglobin": (0.0, 0.3, "fraction", "dermal blood volume fraction C_h (typical 0.001–0.1)"),
    "oxygenation": (0.0, 1.0, "fraction", "oxy-hemoglobin share γ of the blood"),
    "epidermis_mm": (1e-4, 5.0, "mm", "epidermis thickness"),
    "dermis_mm": (1e-3, math.inf, "mm", "dermis thickness (inf = semi-infinite)"),
    "eta": (1.0, 2.0, "", "refractive index of both layers"),
    "dermis_scattering_scale": (0.0, 2.0, "factor", "dermis σs′ relative to the epidermis"),
    "anisotropy": (0.0, 0.95, "", "Henyey–Greenstein g of both layers (transport references only)"),
    "carotene_epidermis": (0.0, 50.0, "µmol/L", "β-carotene in the epidermis (skin ~0.1–1, carotenaemia ~5)"),
    "carotene_blood": (0.0, 20.0, "µmol/L", "β-carotene in the dermal blood (plasma ~0.2–1)"),
    "bilirubin_blood": (0.0, 600.0, "µmol/L", "bilirubin in the dermal blood (normal < 20, jaundice > 50)"),
    "dermis_scattering_500": (0.0, 20.0, "1/mm", "dermis μs′ at 500 nm, a of a(λ/500)^−b (0: the epidermis law × "
                              "dermis_scattering_scale; Jacques 2013 skin 4.6)"),
    "dermis_scattering_power": (0.0, 4.0, "", "b of the dermis law a(λ/500)^−b (Jacques 2013 skin 1.421)"),
}

#: The command-line flag of each skin parameter (CLI, Render Comparison's job command).
SKIN_FLAGS = {
    "melanin": "--melanin",
    "melanin_blend": "--melanin-blend",
    "hemoglobin": "--hemoglobin",
    "oxygenation": "--oxygenation",
    "epidermis_mm": "--epidermis-mm",
    "dermis_mm": "--dermis-mm",
    "eta": "--eta",
    "anisotropy": "--anisotropy",
    "dermis_scattering_scale": "--dermis-scattering-scale",
    "carotene_epidermis": "--carotene-epidermis",
    "carotene_blood": "--carotene-blood",
    "bilirubin_blood": "--bilirubin-blood",
    "dermis_scattering_500": "--dermis-scattering-500",
    "dermis_scattering_power": "--dermis-scattering-power",
}


@dataclass(frozen=True)
class SkinParameters:
    """Physical skin parameters (units and ranges in :data:`PARAMETER_RANGES`)."""

    melanin: float = 0.05
    melanin_blend: float = 0.7
    hemoglobin: float = 0.02
    oxygenation: float = 0.75
    epidermis_mm: float = 0.25
    dermis_mm: float = math.inf
    eta: float = 1.4
    dermis_scattering_scale: float = 0.5
    #: g ≈ 0.8 for skin (Jacques 1998; physics.md §3.2). Diffusion uses σs′ only; the
    #: Monte Carlo and adding-doubling references use σs = σs′/(1 − g) and g.
    anisotropy: float = 0.8
    #: Chromophores beyond Donner & Jensen (2006); 0 keeps their model (chromophores.py cites the spectra).
    carotene_epidermis: float = 0.0
    carotene_blood: float = 0.0
    bilirubin_blood: float = 0.0
    dermis_scattering_500: float = 0.0
    dermis_scattering_power: float = chrom.JACQUES_SKIN_B

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            lo, hi, unit, _ = PARAMETER_RANGES[f.name]
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InputError(f"must be a number, got {value!r}", where=f.name)
            if math.isnan(value) or not lo <= value <= hi:
                raise InputError(f"must be in [{lo:g}, {hi:g}] {unit}, got {value!r}".rstrip(), where=f.name)

    def replace(self, **changes) -> "SkinParameters":
        data = asdict(self)
        data.update({k: v for k, v in changes.items() if v is not None})
        return SkinParameters(**data)

    def to_dict(self) -> dict:
        return asdict(self)


def epidermis_absorption(p: SkinParameters, wavelength_nm) -> np.ndarray:
    """σa of the epidermis (1/mm): C_m[β σ_em + (1−β)σ_pm] + (1 − C_m)σ_base + σ_βc(c_epi)."""
    mel = p.melanin_blend * chrom.eumelanin(wavelength_nm) + (1 - p.melanin_blend) * chrom.pheomelanin(wavelength_nm)
    out = p.melanin * mel + (1 - p.melanin) * chrom.baseline(wavelength_nm)
    if p.carotene_epidermis > 0:
        out = out + chrom.beta_carotene(wavelength_nm, p.carotene_epidermis)
    return out


def dermis_absorption(p: SkinParameters, wavelength_nm) -> np.ndarray:
    """σa of the dermis (1/mm): C_h[γ σ_oxy + (1−γ)σ_deoxy + σ_βc + σ_bili] + (1 − C_h)σ_base."""
    blood = p.oxygenation * chrom.oxyhemoglobin_blood(wavelength_nm) + (1 - p.oxygenation) * chrom.deoxyhemoglobin_blood(
        wavelength_nm
    )
    if p.carotene_blood > 0:
        blood = blood + chrom.beta_carotene(wavelength_nm, p.carotene_blood)
    if p.bilirubin_blood > 0:
        blood = blood + chrom.bilirubin(wavelength_nm, p.bilirubin_blood)
    return p.hemoglobin * blood + (1 - p.hemoglobin) * chrom.baseline(wavelength_nm)


def dermis_scattering(p: SkinParameters, wavelength_nm) -> np.ndarray:
    """Reduced scattering σs′ of the dermis (1/mm): a(λ/500)^−b, or the epidermis law × scale when a = 0."""
    if p.dermis_scattering_500 > 0:
        return chrom.power_law_scattering(wavelength_nm, p.dermis_scattering_500, p.dermis_scattering_power)
    return p.dermis_scattering_scale * chrom.epidermis_scattering(wavelength_nm)


#: Wavelengths the skin spectra are defined for (nm): inside Prahl's hemoglobin table (250–1000 nm), from the
#: near UV where the melanin power laws are still fits of measurements.
WAVELENGTH_RANGE_NM = (300.0, 1000.0)


def skin_stack(p: SkinParameters, wavelengths_nm, outside_eta: float = 1.0, roughness: float = 0.0) -> Stack:
    """Epidermis over dermis, one channel per wavelength (nm, within :data:`WAVELENGTH_RANGE_NM`), under a surface
    of GGX ``roughness`` (0: smooth; a skin preset's is its ``[surface] roughness``)."""
    try:
        lam = np.atleast_1d(np.asarray(wavelengths_nm, dtype=float))
    except (TypeError, ValueError):
        raise InputError(f"must be numbers, got {wavelengths_nm!r}", where="wavelengths_nm") from None
    lo, hi = WAVELENGTH_RANGE_NM
    if lam.ndim != 1 or lam.size == 0 or not np.all(np.isfinite(lam)) or lam.min() < lo or lam.max() > hi:
        raise InputError(f"skin spectra cover {lo:g}–{hi:g} nm (the hemoglobin table and the melanin fits), "
                         f"got {wavelengths_nm!r}", where="wavelengths_nm")
    s_epi = chrom.epidermis_scattering(lam)
    g = np.full(lam.size, p.anisotropy)
    epi = Layer.create(epidermis_absorption(p, lam), sigma_s=s_epi / (1 - g), g=g, thickness_mm=p.epidermis_mm,
                       eta=p.eta, name="epidermis")
    derm = Layer.create(dermis_absorption(p, lam), sigma_s=dermis_scattering(p, lam) / (1 - g), g=g,
                        thickness_mm=p.dermis_mm, eta=p.eta, name="dermis")
    below = p.eta if math.isinf(p.dermis_mm) else 1.0
    return Stack((epi, derm), outside_eta, below, wavelengths_nm=tuple(float(x) for x in lam), roughness=roughness)
