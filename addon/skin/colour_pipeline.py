"""Spectra → RGB in the scene's working space, with colour-science.

A sampled spectrum (reflectance per wavelength) is reconstructed on a 1 nm grid
by linear interpolation (held constant outside the samples), integrated
against the CIE 1931 2° colour-matching functions under an illuminant (D65 by
default), adapted (CAT02) to the working space's white point and converted to
its linear RGB. The resulting linear map is one (3, N) weight matrix; its rows
are normalised so a perfect white reflector gives RGB (1, 1, 1) exactly.
Because the map is linear, RGB profiles are the same weights applied to the
spectral profile at every radius.

References
----------
- CIE 015:2018 Colorimetry (CMFs, illuminants) via colour-science's datasets.
- Sharma, Wu & Dalal (2005), "The CIEDE2000 colour-difference formula", via
  :func:`colour.delta_E`.
"""

from __future__ import annotations

import warnings
from functools import lru_cache

import numpy as np

from ..errors import InputError

#: Blender working-space names → colour-science colourspace names.
WORKING_SPACES = {"Linear Rec.709": "ITU-R BT.709", "Linear Rec.2020": "ITU-R BT.2020", "ACEScg": "ACEScg"}
_ALIASES = {
    "linear rec.709": "Linear Rec.709",
    "rec709": "Linear Rec.709",
    "srgb": "Linear Rec.709",
    "linear srgb": "Linear Rec.709",
    "linear rec.2020": "Linear Rec.2020",
    "rec2020": "Linear Rec.2020",
    "acescg": "ACEScg",
    "aces ap1": "ACEScg",
}
DEFAULT_WORKING_SPACE = "Linear Rec.709"
DEFAULT_ILLUMINANT = "D65"
#: Visible range sampled by the spectral model (nm).
SPECTRAL_RANGE_NM = (380.0, 780.0)
#: Wavelengths (nm) of the 3-sample "RGB shortcut", used directly as R, G, B.
RGB_SHORTCUT_NM = (630.0, 540.0, 465.0)
OBSERVER = "CIE 1931 2 Degree Standard Observer"


def colour_module():
    """Import colour-science quietly (it warns when matplotlib is absent)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import colour
    return colour


def working_space_name(name: str) -> str:
    """Canonical Blender name of a working space (accepts common aliases)."""
    if name in WORKING_SPACES:
        return name
    canon = _ALIASES.get(str(name).strip().lower())
    if canon is None:
        raise InputError(f"unknown working space {name!r}; choose from {', '.join(WORKING_SPACES)}", where="working space")
    return canon


@lru_cache(maxsize=64)  # colour-science's membership tests slugify every key: ~3 ms per call, once per profile
def illuminant_name(name: str) -> str:
    colour = colour_module()
    if name not in colour.SDS_ILLUMINANTS or name not in colour.CCS_ILLUMINANTS[OBSERVER]:
        raise InputError(f"unknown illuminant {name!r} (e.g. D65, D50, A, E)", where="illuminant")
    return name


def sample_wavelengths(step_nm: float) -> np.ndarray:
    """Wavelengths (nm) from 380 to 780 nm at ``step_nm`` (the end point included when it falls on the grid)."""
    if not (0 < step_nm <= 400):
        raise InputError(f"spectral step must be in (0, 400] nm, got {step_nm!r}", where="spectral step")
    lo, hi = SPECTRAL_RANGE_NM
    return np.arange(lo, hi + 1e-9, step_nm)


#: Observers by the field size (degrees) a measurement names.
OBSERVERS = {2: OBSERVER, 10: "CIE 1964 10 Degree Standard Observer"}


@lru_cache(maxsize=64)
def _xyz_weights(wavelengths: tuple[float, ...], illuminant: str, observer: str) -> np.ndarray:
    """(3, N) map of a sampled reflectance spectrum to XYZ (white → Y = 1), linear interpolation on 1 nm."""
    colour = colour_module()
    lam_fine = np.arange(SPECTRAL_RANGE_NM[0], SPECTRAL_RANGE_NM[1] + 0.5, 1.0)
    shape = colour.SpectralShape(lam_fine[0], lam_fine[-1], 1.0)
    cmfs = colour.MSDS_CMFS[observer].copy().align(shape)
    sd = colour.SDS_ILLUMINANTS[illuminant].copy().align(shape)
    xyz_bar = cmfs.values * sd.values[:, None]  # (401, 3)
    lam = np.asarray(wavelengths)
    if lam.size == 1:
        interp = np.ones((lam_fine.size, 1))
    else:
        interp = np.stack([np.interp(lam_fine, lam, np.eye(lam.size)[j]) for j in range(lam.size)], axis=1)
    w = xyz_bar.T @ interp / xyz_bar[:, 1].sum()
    w.setflags(write=False)
    return w


def xyz_weights(wavelengths_nm, illuminant: str = DEFAULT_ILLUMINANT, observer: int = 2) -> np.ndarray:
    """(3, N) matrix mapping a reflectance spectrum at ``wavelengths_nm`` to CIE XYZ (Y of white = 1)
    for the 2° (CIE 1931) or 10° (CIE 1964) observer."""
    if observer not in OBSERVERS:
        raise InputError(f"observer must be 2 or 10 (degrees), got {observer!r}", where="observer")
    lam = tuple(float(x) for x in np.atleast_1d(wavelengths_nm))
    return _xyz_weights(lam, illuminant_name(illuminant), OBSERVERS[observer])


def xyz_to_lab(xyz: np.ndarray, illuminant: str = DEFAULT_ILLUMINANT, observer: int = 2) -> np.ndarray:
    """CIELAB of XYZ (…, 3) relative to the illuminant's white for that observer."""
    colour = colour_module()
    return colour.XYZ_to_Lab(np.asarray(xyz, dtype=float), illuminant=colour.CCS_ILLUMINANTS[OBSERVERS[observer]][illuminant])


@lru_cache(maxsize=64)
def _weights(wavelengths: tuple[float, ...], illuminant: str, working_space: str) -> np.ndarray:
    colour = colour_module()
    xyz_w = _xyz_weights(wavelengths, illuminant, OBSERVER)
    space = colour.RGB_COLOURSPACES[WORKING_SPACES[working_space]]
    xy_ill = colour.CCS_ILLUMINANTS[OBSERVER][illuminant]
    m = colour.XYZ_to_RGB(np.eye(3), space, illuminant=xy_ill, chromatic_adaptation_transform="CAT02").T
    w = m @ xyz_w
    w /= w.sum(axis=1, keepdims=True)
    w.setflags(write=False)
    return w


def rgb_weights(wavelengths_nm, illuminant: str = DEFAULT_ILLUMINANT, working_space: str = DEFAULT_WORKING_SPACE) -> np.ndarray:
    """(3, N) matrix mapping a spectrum sampled at ``wavelengths_nm`` to linear RGB of the working space."""
    lam = tuple(float(x) for x in np.atleast_1d(wavelengths_nm))
    if any(b <= a for a, b in zip(lam, lam[1:])):
        raise InputError("wavelengths must be strictly increasing", where="wavelengths_nm")
    return _weights(lam, illuminant_name(illuminant), working_space_name(working_space))


def spectrum_to_rgb(values: np.ndarray, wavelengths_nm, illuminant: str = DEFAULT_ILLUMINANT,
                    working_space: str = DEFAULT_WORKING_SPACE) -> np.ndarray:
    """RGB of spectra with wavelengths on axis 0: (N, …) → (3, …)."""
    w = rgb_weights(wavelengths_nm, illuminant, working_space)
    return np.tensordot(w, np.asarray(values, dtype=float), axes=(1, 0))


def rgb_to_lab(rgb: np.ndarray, working_space: str = DEFAULT_WORKING_SPACE, illuminant: str = DEFAULT_ILLUMINANT) -> np.ndarray:
    """CIELAB (white = the illuminant) of linear working-space RGB (…, 3)."""
    colour = colour_module()
    space = colour.RGB_COLOURSPACES[WORKING_SPACES[working_space_name(working_space)]]
    xy = colour.CCS_ILLUMINANTS[OBSERVER][illuminant_name(illuminant)]
    xyz = colour.RGB_to_XYZ(np.asarray(rgb, dtype=float), space, illuminant=xy, chromatic_adaptation_transform="CAT02")
    return colour.XYZ_to_Lab(xyz, illuminant=xy)


def delta_e2000(rgb_a: np.ndarray, rgb_b: np.ndarray, working_space: str = DEFAULT_WORKING_SPACE) -> np.ndarray:
    """CIEDE2000 difference of two linear RGB colours (…, 3)."""
    colour = colour_module()
    return colour.delta_E(rgb_to_lab(rgb_a, working_space), rgb_to_lab(rgb_b, working_space), method="CIE 2000")
