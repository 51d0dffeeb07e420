"""The profile models behind one small interface, registered once by name.

A model answers three questions about a stack (in the style of pbrt-v4's BSSRDF interface: small, exact,
explained):

* :meth:`ProfileModel.spectra` — the top-lit (and, for the multipole family, bottom-lit) Hankel spectra
  R̂(k), T̂(k) on a k-grid, per unit flux entering the top;
* :meth:`ProfileModel.totals` — R and T per channel without any inverse transform;
* :attr:`ProfileModel.supports` — what it can describe (one index only, the same medium above and below a
  finite stack, one semi-infinite layer only), and :attr:`ProfileModel.fallback` — what to use otherwise.

Models whose sources reach the surface (``surface_sources``: the beam models and transport) also give their
exact single scattering in r (:meth:`ProfileModel.single_scattering`), which :func:`.profile.compute_profile`
adds after the inverse transform. :func:`.profile.compute_profile`, the bake, the bench and the accuracy
study look a model up with :func:`get_model` instead of branching on its name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .beam_stack import (beam_stack_spectra, beam_totals, guarded_totals, single_scattering_profile,
                         single_scattering_totals)
from .layers import Stack
from .multipole import slab_profile_images, slab_spectra
from .stacking import StackSpectra, combine_layers

#: Default relative error target of the totals (``--tolerance``).
DEFAULT_TOLERANCE = 1e-4


@dataclass(frozen=True)
class Supports:
    """What a model can describe; a stack outside it gets the model's ``fallback`` (or a refusal)."""

    one_index: bool = False  # needs one refractive index for all layers
    same_medium_below: bool = False  # a finite stack needs the same medium above and below (adding-doubling)
    denser_than_outside: bool = False  # needs η ≥ the medium above (iadpython does not converge below 1)
    one_semi_infinite_layer: bool = False  # describes one semi-infinite layer only (the dipole)
    anisotropy: bool = False  # uses the phase function's g (else only σs′ = σs (1 − g))
    rough_surface: bool = False  # a rough top face (Stack.roughness) changes what leaves it


class ProfileModel:
    """One radial-profile model. Subclasses set the class attributes and override the methods they use."""

    name: str = ""
    summary: str = ""
    supports: Supports = Supports()
    #: model used when a stack is outside :attr:`supports` (None: refuse)
    fallback: str | None = None
    #: sources reach the surface: R ∝ 1/r at r → 0, spectra smoothed by a Gaussian, single scattering exact in r
    surface_sources: bool = False
    #: the adding equations of :mod:`.stacking` fold the layers (``combine`` applies)
    stacks_layers: bool = False

    def spectra(self, stack: Stack, k: np.ndarray, combine: str, tolerance: float) -> StackSpectra:
        """R̂(k), T̂(k) (C, Nk) and the collimated T (C,). Surface-source models: ``k[0] == 0``, no single scattering."""
        raise NotImplementedError

    def totals(self, stack: Stack, combine: str = "aware", tolerance: float = DEFAULT_TOLERANCE
               ) -> tuple[np.ndarray, np.ndarray]:
        """(R_total, T_total incl. collimated) per channel, R + T ≤ 1."""
        raise NotImplementedError

    def single_scattering(self, stack: Stack, r_mm: np.ndarray, tolerance: float) -> np.ndarray:
        """R_ss(r) (C, Nr), 1/mm², of a surface-source model (not in :meth:`spectra`)."""
        raise NotImplementedError

    def single_scattering_totals(self, stack: Stack, tolerance: float) -> np.ndarray:
        """∫R_ss 2πr dr (C,) of a surface-source model."""
        raise NotImplementedError

    def exact_totals(self, stack: Stack) -> tuple[np.ndarray, np.ndarray] | None:
        """(R, T) the profile is rescaled to after the transform (None: keep the spectra's own totals)."""
        return None

    def direct_profile(self, stack: Stack, r_mm: np.ndarray) -> np.ndarray | None:
        """R(r) (C, Nr) in closed form, replacing the inverse transform (None: transform the spectra)."""
        return None

    def clear_caches(self) -> None:
        """Forget memoised per-channel results (the bench's cold timings)."""

    def notes(self, stack: Stack, tolerance: float) -> list[str]:
        """Warnings about this model's accuracy on ``stack`` at ``tolerance`` that the profile should carry."""
        if stack.roughness > 0 and not self.supports.rough_surface:
            return [f"the {self.name} model treats the top face as smooth (roughness {stack.roughness:g} ignored: "
                    "a rough face lets a few % more light out; --model transport models it)"]
        return []

    def grid_info(self, stack: Stack, tolerance: float) -> dict:
        """Numbers about the solution's resolution for the profile's ``grid`` (none by default)."""
        return {}

    def check(self, stack: Stack) -> None:
        """Refuse a stack the model cannot describe and has no fallback for (InputError)."""
        if self.supports.one_semi_infinite_layer and (len(stack.layers) != 1 or not stack.layers[0].is_semi_infinite):
            raise InputError(
                f"the {self.name} describes one semi-infinite layer only; this stack has "
                f"{len(stack.layers)} layer(s), last thickness {stack.layers[-1].thickness_mm} mm: "
                "use --model multipole", where=f"--model {self.name}")

    def unsupported(self, stack: Stack) -> str | None:
        """Why a stack is outside what the model supports (then :attr:`fallback` is used), or None."""
        if self.supports.one_index and len({layer.eta for layer in stack.layers}) > 1:
            return "needs one refractive index for all layers"
        if self.supports.same_medium_below and not stack.layers[-1].is_semi_infinite \
                and stack.below_eta != stack.outside_eta:
            return "needs the same medium above and below a finite stack"
        if self.supports.denser_than_outside and any(layer.eta < stack.outside_eta for layer in stack.layers):
            return "needs layers at least as dense as the medium above (eta >= outside_eta)"
        return None


def layer_spectra(stack: Stack, k: np.ndarray) -> list[StackSpectra]:
    """Per-layer multipole spectra for light from above and from below, on a shared k-grid."""
    out = []
    for i, layer in enumerate(stack.layers):
        a_top, a_bot = stack.boundary_factors(i)
        args = (layer.sigma_a, layer.sigma_s_reduced, layer.thickness_mm)
        r_d, t_d, coll = slab_spectra(*args, a_top, a_bot, k)
        r_u, t_u, _ = slab_spectra(*args, a_bot, a_top, k)
        out.append(StackSpectra(r_d, t_d, r_u, t_u, coll))
    return out


def stack_spectra(stack: Stack, k: np.ndarray, combine: str = "aware") -> StackSpectra:
    """Multipole spectra R̂(k), T̂(k) of the whole stack (top-lit and bottom-lit), layers folded by ``combine``."""
    return combine_layers(layer_spectra(stack, k), combine)


class Multipole(ProfileModel):
    name = "multipole"
    summary = "Donner & Jensen 2005 multipole per layer, layers stacked by the adding equations in k"
    stacks_layers = True

    def spectra(self, stack, k, combine, tolerance):
        return stack_spectra(stack, k, combine)

    def totals(self, stack, combine="aware", tolerance=DEFAULT_TOLERANCE):
        s = stack_spectra(stack, np.array([0.0]), combine)
        return s.R_down[:, 0], s.T_down[:, 0] + s.T_collimated


class Dipole(Multipole):
    name = "dipole"
    summary = "Jensen et al. 2001 dipole, one semi-infinite layer, closed form in r"
    supports = Supports(one_semi_infinite_layer=True)

    def direct_profile(self, stack, r_mm):
        layer = stack.layers[0]
        a_top, _ = stack.boundary_factors(0)
        return np.array([slab_profile_images(layer.sigma_a[c], layer.sigma_s_reduced[c], math.inf, a_top, 1.0,
                                             r_mm, 0)[0] for c in range(layer.channels)])


class _AddingDoublingTotals:
    """Mixin: exact totals from adding-doubling (iadpython; handles g and the Fresnel faces exactly)."""

    def totals(self, stack, combine="aware", tolerance=DEFAULT_TOLERANCE):
        from .adding_doubling import stack_totals

        return stack_totals(stack)

    def clear_caches(self):
        from .adding_doubling import _totals

        _totals.cache_clear()


class MultipoleAD(_AddingDoublingTotals, Multipole):
    name = "multipole-ad"
    summary = "multipole shapes rescaled to the exact adding-doubling totals"
    supports = Supports(one_index=True, same_medium_below=True, denser_than_outside=True, anisotropy=True)
    fallback = "multipole"

    def exact_totals(self, stack):
        from .adding_doubling import stack_totals

        return stack_totals(stack)


class BeamDiffusion(ProfileModel):
    name = "pbd"
    summary = "photon beam diffusion solved through all layers at once, plus exact single scattering"
    supports = Supports(anisotropy=True)
    surface_sources = True

    def spectra(self, stack, k, combine, tolerance):
        return beam_stack_spectra(stack, k, self.name)

    def totals(self, stack, combine="aware", tolerance=DEFAULT_TOLERANCE):
        return beam_totals(stack, self.name)

    def single_scattering(self, stack, r_mm, tolerance):
        return single_scattering_profile(stack, r_mm)

    def single_scattering_totals(self, stack, tolerance):
        return single_scattering_totals(stack)

    def clear_caches(self):
        from .beam_diffusion import clear_single_scattering_tables, clear_single_scattering_totals

        clear_single_scattering_totals()
        clear_single_scattering_tables()


class BeamDiffusionAD(_AddingDoublingTotals, BeamDiffusion):
    name = "pbd-ad"
    summary = "pbd with the exact adding-doubling total, the difference placed in the near field"
    supports = Supports(one_index=True, same_medium_below=True, denser_than_outside=True, anisotropy=True)
    fallback = "pbd"

    def clear_caches(self):
        _AddingDoublingTotals.clear_caches(self)
        BeamDiffusion.clear_caches(self)


class Transport(ProfileModel):
    name = "transport"
    summary = ("radiative transfer per spatial frequency (discrete ordinates: eigenmodes per layer, adding), "
               "single scattering exact")
    supports = Supports(one_index=True, anisotropy=True, rough_surface=True)
    fallback = "pbd"
    surface_sources = True

    def spectra(self, stack, k, combine, tolerance):
        from .transport import transport_spectra

        R, T, coll, r_coll = transport_spectra(stack, k, tolerance)
        return StackSpectra(R, T, np.zeros_like(R), np.zeros_like(T), coll, r_coll)

    def totals(self, stack, combine="aware", tolerance=DEFAULT_TOLERANCE):
        from .transport import single_scattering_totals as ss_totals
        from .transport import transport_spectra

        ms, tt, coll, r_coll = transport_spectra(stack, np.array([0.0]), tolerance)
        R = ms[:, 0] + ss_totals(stack, tolerance) + r_coll
        T = tt[:, 0] + coll
        return guarded_totals(R, T, self.name)

    def grid_info(self, stack, tolerance):
        from .transport import near_field_resolved_from

        return {"near_field_resolved_from_mm": near_field_resolved_from(stack, tolerance)}

    def notes(self, stack, tolerance):
        from .transport import setting_warning, totals_note

        return [note for note in (setting_warning(stack, tolerance), totals_note(stack, tolerance)) if note]

    def single_scattering(self, stack, r_mm, tolerance):
        from .transport import single_scattering_profile as ss_profile

        return ss_profile(stack, r_mm, tolerance)

    def single_scattering_totals(self, stack, tolerance):
        from .transport import single_scattering_totals as ss_totals

        return ss_totals(stack, tolerance)

    def clear_caches(self):
        """Forget every result that depends on the skin's values; the quadrature's phase and scattering matrices
        (per g, like the half-space table) stay."""
        from .beam_diffusion import clear_single_scattering_tables, clear_single_scattering_totals
        from .transport import _channel_cached, clear_layer_cache

        _channel_cached.cache_clear()
        clear_layer_cache()
        clear_single_scattering_totals()
        clear_single_scattering_tables()


#: Every model by name, in the order the CLI lists them.
REGISTRY: dict[str, ProfileModel] = {m.name: m for m in (Multipole(), Dipole(), MultipoleAD(), BeamDiffusion(),
                                                         BeamDiffusionAD(), Transport())}
MODELS = tuple(REGISTRY)
#: The model the product (bake, render) uses by default: it measures best against the
#: Monte Carlo reference (README "Model error").
BEST_MODEL = "transport"


def get_model(name: str) -> ProfileModel:
    """The registered model ``name`` (InputError naming ``--model`` for an unknown one)."""
    try:
        return REGISTRY[name]
    except (KeyError, TypeError):
        raise InputError(f"unknown model {name!r}; choose from {', '.join(MODELS)}", where="--model") from None


def usable_model(stack: Stack, model: str) -> tuple[str, str | None]:
    """(model, note): the model itself, or its fallback with the reason when the stack is outside what it supports."""
    m = get_model(model)
    why = m.unsupported(stack)
    if why is None or m.fallback is None:
        return model, None
    return m.fallback, f"{model} {why}; used {m.fallback}"
