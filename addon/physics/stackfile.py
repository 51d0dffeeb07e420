"""Reading and validating stack files (TOML).

Schema (all lengths mm, coefficients 1/mm)::

    outside_eta = 1.0            # medium above (default 1.0)
    below_eta = 1.0              # medium below the last layer (default 1.0)
    channels = ["R", "G", "B"]   # or: wavelengths_nm = [450, 550, 650]
    roughness = 0.0              # GGX roughness of the top face, 0–1 (default 0: smooth)

    [[layers]]                   # one table per layer, top first
    name = "epidermis"
    thickness_mm = 0.25          # float, or inf (last layer only)
    eta = 1.4
    sigma_a = [0.1, 0.45, 3.0]
    sigma_s_reduced = [4.5, 6.0, 6.0]   # or: sigma_s = [...] and g = [...]
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from ..errors import InputError, check_table, read_toml
from .layers import Layer, Stack

TOP_KEYS = {"outside_eta", "below_eta", "channels", "wavelengths_nm", "layers", "name", "description", "roughness"}
LAYER_KEYS = {"name", "thickness_mm", "eta", "sigma_a", "sigma_s_reduced", "sigma_s", "g"}


def _number(value: Any, key: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"'{key}' must be a number, got {value!r}", where=where)
    return float(value)


def stack_from_dict(data: dict, where: str = "stack") -> Stack:
    """Build a :class:`Stack` from parsed TOML/JSON data, naming ``where`` in errors."""
    check_table(data, TOP_KEYS, where)
    layers_raw = data.get("layers")
    if not isinstance(layers_raw, list) or not layers_raw:
        raise InputError("needs at least one [[layers]] table", where=where)
    channels = data.get("channels")
    wavelengths = data.get("wavelengths_nm")
    if channels is not None and wavelengths is not None:
        raise InputError("give 'channels' or 'wavelengths_nm', not both", where=where)
    if channels is not None and (
        not isinstance(channels, list) or not channels or not all(isinstance(c, str) for c in channels)
    ):
        raise InputError(f"'channels' must be a list of labels, got {channels!r}", where=where)
    if wavelengths is not None:
        if not isinstance(wavelengths, list) or not wavelengths:
            raise InputError("'wavelengths_nm' must be a non-empty list of numbers", where=where)
        wavelengths = [_number(w, "wavelengths_nm", where) for w in wavelengths]
        if any(not (100.0 <= w <= 3000.0) for w in wavelengths):
            raise InputError(f"'wavelengths_nm' must lie in 100–3000 nm, got {wavelengths}", where=where)
    n_ch = len(channels) if channels else (len(wavelengths) if wavelengths else None)
    layers = []
    for i, raw in enumerate(layers_raw):
        name = raw.get("name", f"layer{i + 1}") if isinstance(raw, dict) else f"layer{i + 1}"
        lw = f"{where}: layer {i + 1} ('{name}')"
        check_table(raw, LAYER_KEYS, lw, required=("thickness_mm", "eta", "sigma_a"))
        thickness = raw["thickness_mm"]
        if isinstance(thickness, str) and thickness.strip().lower() == "inf":
            thickness = math.inf
        thickness = _number(thickness, "thickness_mm", lw)
        layer = Layer.create(
            raw["sigma_a"],
            raw.get("sigma_s_reduced"),
            thickness,
            _number(raw["eta"], "eta", lw),
            str(name),
            sigma_s=raw.get("sigma_s"),
            g=raw.get("g"),
            channels=n_ch,
            where=lw,
        )
        n_ch = layer.channels
        layers.append(layer)
    try:
        return Stack(
            tuple(layers),
            _number(data.get("outside_eta", 1.0), "outside_eta", where),
            _number(data.get("below_eta", 1.0), "below_eta", where),
            tuple(channels) if channels else (),
            tuple(wavelengths) if wavelengths else None,
            _number(data.get("roughness", 0.0), "roughness", where),
        )
    except InputError as exc:
        if exc.where and exc.where.startswith(where):
            raise
        raise InputError(str(exc), where=where) from None


def load_stack(path: str | Path) -> Stack:
    """Read a stack TOML file; every problem raises :class:`InputError` naming the file."""
    return stack_from_dict(read_toml(path), where=str(Path(path)))


def stack_to_dict(stack: Stack) -> dict:
    """The stack-file table of a stack (σs and g where the layer has g, else σs′): :func:`stack_from_dict`'s inverse."""
    layers = []
    for layer in stack.layers:
        row = {"name": layer.name, "thickness_mm": "inf" if layer.is_semi_infinite else layer.thickness_mm,
               "eta": layer.eta, "sigma_a": layer.sigma_a.tolist()}
        if layer.g is None:
            row["sigma_s_reduced"] = layer.sigma_s_reduced.tolist()
        else:
            row["sigma_s"] = (layer.sigma_s_reduced / (1.0 - layer.g)).tolist()
            row["g"] = layer.g.tolist()
        layers.append(row)
    out = {"outside_eta": stack.outside_eta, "below_eta": stack.below_eta, "layers": layers}
    if stack.roughness > 0:
        out["roughness"] = stack.roughness
    if stack.wavelengths_nm is not None:
        out["wavelengths_nm"] = list(stack.wavelengths_nm)
    elif stack.channels:
        out["channels"] = list(stack.channels)
    return out
