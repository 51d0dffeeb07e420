"""Absorption and scattering spectra of skin chromophores (mm⁻¹, λ in nm).

References
----------
- Donner, C. & Jensen, H. W. (2006), "A Spectral BSSRDF for Shading Human
  Skin", EGSR, eqs. 3–8 (as quoted in physics.md §4.1): melanin power laws,
  baseline, reduced scattering, dermis scattering at half the epidermis.
- Jacques, S. L. (1998), "Skin Optics", OMLC News (omlc.org/news/jan98/
  skinoptics.html): melanosome law 6.6×10¹¹ λ^−3.33 cm⁻¹ (= 6.6×10¹⁰ mm⁻¹)
  and the bloodless-skin baseline 0.244 + 85.3 e^{−(λ−154)/66.2} cm⁻¹.
- Prahl, S. (OMLC), "Tabulated molar extinction coefficient for hemoglobin
  in water" (``data/hemoglobin_prahl.csv``); whole-blood conversion
  σa = ln(10) ε · 150 g/L / 64 500 g/mol (physics.md §4.2).
- PhotochemCAD (Du et al. 1998, Photochem. Photobiol. 68:141; Dixon et al. 2005, 81:212) via Prahl (OMLC):
  molar extinction of β-carotene in hexane (entry 041, 139 500 cm⁻¹/M at 451 nm) and of bilirubin in
  chloroform (entry 119, 55 000 cm⁻¹/M at 450.8 nm), ``data/*_photochemcad.csv``; σa = ln(10) ε c.
- Jacques, S. L. (2013), "Optical properties of biological tissues: a review", Phys. Med. Biol. 58:R37,
  Table 2: reduced scattering of skin μs′ = a (λ/500 nm)^−b, a = 46.0 cm⁻¹ (4.6 mm⁻¹), b = 1.421 (mean of the
  skin/dermis fits).
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import numpy as np

#: Eumelanin: 6.6×10¹⁰ λ^−3.33 mm⁻¹ (Jacques 1998 melanosome law, cm⁻¹ → mm⁻¹; D&J 2006 eq. 3).
EUMELANIN_K, EUMELANIN_P = 6.6e10, 3.33
#: Pheomelanin: 2.9×10¹⁴ λ^−4.75 mm⁻¹ (D&J 2006 eq. 4).
PHEOMELANIN_K, PHEOMELANIN_P = 2.9e14, 4.75
#: Baseline of bloodless tissue: 0.0244 + 8.53 e^{−(λ−154)/66.2} mm⁻¹ (Jacques 1998; D&J 2006 eq. 5).
BASELINE = (0.0244, 8.53, 154.0, 66.2)
#: Whole blood: 150 g/L hemoglobin of molar mass 64 500 g/mol (Prahl, OMLC).
BLOOD_G_PER_L, HB_G_PER_MOL = 150.0, 64500.0
#: Reduced scattering of the epidermis: 14.74 λ^−0.22 + 2.2×10¹¹ λ^−4 mm⁻¹ (D&J 2006 eq. 8).
SCATTER_MIE, SCATTER_MIE_P, SCATTER_RAYLEIGH = 14.74, 0.22, 2.2e11
#: Jacques (2013) skin average: μs′(500 nm) = 4.6 mm⁻¹, power b = 1.421.
JACQUES_SKIN_A_MM, JACQUES_SKIN_B = 4.6, 1.421
#: Molar masses (g/mol) of β-carotene (C40H56) and bilirubin (C33H36N4O6), for µg/dL ↔ µmol/L.
CAROTENE_G_PER_MOL, BILIRUBIN_G_PER_MOL = 536.87, 584.66

DATA_DIR = Path(__file__).resolve().parent / "data"


def _nm(wavelength_nm) -> np.ndarray:
    lam = np.atleast_1d(np.asarray(wavelength_nm, dtype=float))
    if not np.all(np.isfinite(lam)) or np.any(lam <= 0):
        raise ValueError(f"wavelengths must be finite and > 0 nm, got {wavelength_nm!r}")
    return lam


def eumelanin(wavelength_nm) -> np.ndarray:
    """Eumelanin absorption σa (1/mm) at λ (nm)."""
    return EUMELANIN_K * _nm(wavelength_nm) ** -EUMELANIN_P


def pheomelanin(wavelength_nm) -> np.ndarray:
    """Pheomelanin absorption σa (1/mm) at λ (nm)."""
    return PHEOMELANIN_K * _nm(wavelength_nm) ** -PHEOMELANIN_P


def baseline(wavelength_nm) -> np.ndarray:
    """Absorption of bloodless, melanin-free tissue (1/mm) at λ (nm)."""
    c, a, l0, w = BASELINE
    return c + a * np.exp(-(_nm(wavelength_nm) - l0) / w)


@lru_cache(maxsize=1)
def hemoglobin_table() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Prahl's table: (λ nm, ε HbO₂, ε Hb) in cm⁻¹/M."""
    data = np.loadtxt(DATA_DIR / "hemoglobin_prahl.csv", delimiter=",", comments="#", skiprows=8)
    return data[:, 0], data[:, 1], data[:, 2]


def _blood(eps: np.ndarray, lam_tab: np.ndarray, lam: np.ndarray) -> np.ndarray:
    if lam.min() < lam_tab[0] or lam.max() > lam_tab[-1]:
        raise ValueError(f"hemoglobin data cover {lam_tab[0]:g}–{lam_tab[-1]:g} nm, got {lam.min():g}–{lam.max():g}")
    eps_l = np.interp(lam, lam_tab, eps)
    return math.log(10.0) * eps_l * BLOOD_G_PER_L / HB_G_PER_MOL / 10.0  # cm⁻¹ → mm⁻¹


def oxyhemoglobin_blood(wavelength_nm) -> np.ndarray:
    """σa (1/mm) of whole blood with fully oxygenated hemoglobin."""
    lam_tab, oxy, _ = hemoglobin_table()
    return _blood(oxy, lam_tab, _nm(wavelength_nm))


def deoxyhemoglobin_blood(wavelength_nm) -> np.ndarray:
    """σa (1/mm) of whole blood with deoxygenated hemoglobin."""
    lam_tab, _, deoxy = hemoglobin_table()
    return _blood(deoxy, lam_tab, _nm(wavelength_nm))


def epidermis_scattering(wavelength_nm) -> np.ndarray:
    """Reduced scattering σs′ (1/mm) of the epidermis (Mie-like + Rayleigh)."""
    lam = _nm(wavelength_nm)
    return SCATTER_MIE * lam**-SCATTER_MIE_P + SCATTER_RAYLEIGH * lam**-4.0


@lru_cache(maxsize=None)
def _photochemcad(name: str) -> tuple[np.ndarray, np.ndarray]:
    lines = (DATA_DIR / f"{name}_photochemcad.csv").read_text(encoding="utf-8").splitlines()
    data = np.loadtxt([ln for ln in lines if ln and ln[0].isdigit()], delimiter=",")
    return data[:, 0], np.maximum(data[:, 1], 0.0)  # negative entries are the instrument's baseline noise


def _molar(name: str, wavelength_nm, micromolar: float) -> np.ndarray:
    """σa (1/mm) of ``micromolar`` µmol/L of a PhotochemCAD compound: ln(10) ε c, 0 beyond the table (700 nm)."""
    lam_tab, eps = _photochemcad(name)
    eps_l = np.interp(_nm(wavelength_nm), lam_tab, eps, left=float(eps[0]), right=0.0)
    return math.log(10.0) * eps_l * micromolar * 1e-6 / 10.0  # cm⁻¹ → mm⁻¹


def beta_carotene(wavelength_nm, micromolar: float = 1.0) -> np.ndarray:
    """σa (1/mm) of β-carotene at ``micromolar`` µmol/L (its hexane spectrum; no absorption above ~530 nm)."""
    return _molar("beta_carotene", wavelength_nm, micromolar)


def bilirubin(wavelength_nm, micromolar: float = 1.0) -> np.ndarray:
    """σa (1/mm) of bilirubin at ``micromolar`` µmol/L (its chloroform spectrum, peak at 451 nm)."""
    return _molar("bilirubin", wavelength_nm, micromolar)


def power_law_scattering(wavelength_nm, a_500_mm: float, b: float) -> np.ndarray:
    """Reduced scattering μs′ = a (λ/500 nm)^−b (1/mm), the form of Jacques (2013) eq. 2 without Rayleigh."""
    return a_500_mm * (_nm(wavelength_nm) / 500.0) ** -b
