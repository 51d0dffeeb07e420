"""Preset library: built-in data files in ``presets/`` plus user presets.

One TOML schema for both kinds of preset::

    name = "fitzpatrick_iii"          # [a-z0-9_]+, equal to the file name
    label = "Fitzpatrick III (medium)"
    kind = "skin"                     # or "stack"
    description = "one line"
    source = "where the values come from, or the reasoning"
    [skin]                            # kind = "skin": physical parameters (addon.skin)
    melanin = 0.06
    melanin_blend = 0.7
    hemoglobin = 0.02
    [surface]                         # optional
    roughness = 0.35
    [stack]                           # kind = "stack": a stack file's content (addon.stackfile)

User presets live in ``$XDG_CONFIG_HOME/multilayer_skin/presets`` (default
``~/.config/…``; ``MULTILAYER_SKIN_PRESET_DIR`` overrides it) outside Blender
and in the extension's user directory inside it. A user preset named like a
built-in one shadows it, with a notice.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError, check_table, read_toml
from ..physics.layers import Stack
from ..physics.stackfile import stack_from_dict
from .parameters import PARAMETER_RANGES, SkinParameters

BUILTIN_DIR = Path(__file__).resolve().parents[2] / "presets"
PRESET_KEYS = {"name", "label", "kind", "description", "source", "anchor", "skin", "stack", "surface"}
SURFACE_RANGES = {"roughness": (0.0, 1.0)}
KINDS = ("skin", "stack")
_NAME = re.compile(r"^[a-z0-9_]+$")


#: Skin's surface roughness where a preset or the user gives none (Blender's Roughness; the built-in skins' value).
DEFAULT_ROUGHNESS = 0.4


@dataclass
class Preset:
    """A validated preset. Exactly one of ``skin`` / ``stack`` is set, per ``kind``."""

    name: str
    kind: str
    label: str
    description: str
    source: str
    skin: SkinParameters | None = None
    stack_data: dict | None = None
    surface: dict = field(default_factory=dict)
    origin: str = "builtin"
    path: Path | None = None
    #: Id of the measured skin colour (``skin.anchors``) a skin preset represents ("" for none).
    anchor: str = ""

    @property
    def roughness(self) -> float:
        """The surface's GGX roughness (``[surface] roughness``, else :data:`DEFAULT_ROUGHNESS`)."""
        return float(self.surface.get("roughness", DEFAULT_ROUGHNESS))

    @property
    def stack(self) -> Stack | None:
        return None if self.stack_data is None else stack_from_dict(self.stack_data, where=f"preset '{self.name}'")

    def to_dict(self) -> dict:
        out = {"name": self.name, "label": self.label, "kind": self.kind, "description": self.description,
               "source": self.source}
        if self.skin is not None:
            out["skin"] = self.skin.to_dict()
        if self.stack_data is not None:
            out["stack"] = self.stack_data
        if self.anchor:
            out["anchor"] = self.anchor
        if self.surface:
            out["surface"] = dict(self.surface)
        return out


def user_dir() -> Path:
    """Directory of user presets outside Blender (created on save, not on read)."""
    env = os.environ.get("MULTILAYER_SKIN_PRESET_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "multilayer_skin" / "presets"


def preset_from_dict(data: dict, where: str, origin: str = "builtin", path: Path | None = None) -> Preset:
    """Validate parsed preset data; errors name ``where`` (the file) and the key."""
    check_table(data, PRESET_KEYS, where, required=("name", "kind", "description"))
    for key in ("name", "kind", "label", "description", "source", "anchor"):
        if key in data and not isinstance(data[key], str):
            raise InputError(f"'{key}' must be a string, got {data[key]!r}", where=where)
    name = data["name"]
    if not _NAME.match(name):
        raise InputError(f"'name' must match [a-z0-9_]+, got {name!r}", where=where)
    kind = data["kind"]
    if kind not in KINDS:
        raise InputError(f"'kind' must be one of {KINDS}, got {kind!r}", where=where)
    skin = stack_data = None
    if kind == "skin":
        if "stack" in data:
            raise InputError("a 'skin' preset cannot have a [stack] table", where=where)
        raw = data.get("skin")
        if not isinstance(raw, dict):
            raise InputError("needs a [skin] table", where=where)
        bad = set(raw) - set(PARAMETER_RANGES)
        if bad:
            raise InputError(f"unknown key(s) {sorted(bad)} in [skin]; allowed: {sorted(PARAMETER_RANGES)}", where=where)
        values = {k: (math.inf if isinstance(v, str) and v.lower() == "inf" else v) for k, v in raw.items()}
        try:
            skin = SkinParameters(**values)
        except InputError as exc:
            raise InputError(f"[skin] {exc}", where=where) from None
    else:
        if "skin" in data:
            raise InputError("a 'stack' preset cannot have a [skin] table", where=where)
        stack_data = data.get("stack")
        if not isinstance(stack_data, dict):
            raise InputError("needs a [stack] table", where=where)
        stack_from_dict(stack_data, where=f"{where}: [stack]")
    anchor = data.get("anchor", "")
    if anchor:
        from .anchors import load_anchors

        if kind != "skin":
            raise InputError("'anchor' names the measured colour of a skin preset; a stack preset has none", where=where)
        if anchor not in load_anchors():
            raise InputError(f"unknown anchor {anchor!r}; see `multilayer-skin anchors`", where=where)
    surface = data.get("surface", {})
    if not isinstance(surface, dict):
        raise InputError("'surface' must be a table", where=where)
    for key, value in surface.items():
        if key not in SURFACE_RANGES:
            raise InputError(f"unknown key '{key}' in [surface]; allowed: {sorted(SURFACE_RANGES)}", where=where)
        lo, hi = SURFACE_RANGES[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
            raise InputError(f"[surface] '{key}' must be a number in [{lo}, {hi}], got {value!r}", where=where)
    return Preset(name, kind, data.get("label", name), data["description"], data.get("source", ""), skin,
                  stack_data, dict(surface), origin, path, anchor)


def load_preset_file(path: str | Path, origin: str = "builtin") -> Preset:
    """Read and validate one preset file."""
    p = Path(path)
    data = read_toml(p)
    preset = preset_from_dict(data, str(p), origin, p)
    if preset.name != p.stem:
        raise InputError(f"'name' is {preset.name!r} but the file is named {p.name!r}", where=str(p))
    return preset


# ----------------------------------------------------------------------------- writing
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return "inf" if v == math.inf else repr(float(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} to TOML")


def _toml_table(data: dict, prefix: str) -> list[str]:
    scalars = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict) and not (
        isinstance(v, list) and v and isinstance(v[0], dict))]
    lines = ([f"[{prefix}]"] if prefix else []) + scalars
    for k, v in data.items():
        if isinstance(v, dict):
            lines += ["", *_toml_table(v, f"{prefix}.{k}" if prefix else k)]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines += ["", f"[[{prefix + '.' if prefix else ''}{k}]]", *_toml_table(item, "")]
    return lines


def preset_to_toml(preset: Preset) -> str:
    return "\n".join(_toml_table(preset.to_dict(), "")) + "\n"


def save_preset(preset: Preset, directory: str | Path | None = None) -> Path:
    """Write ``preset`` as ``<directory>/<name>.toml`` (default: the user directory); returns the path."""
    d = Path(directory) if directory is not None else user_dir()
    try:
        d.mkdir(parents=True, exist_ok=True)
        path = d / f"{preset.name}.toml"
        tmp = path.with_suffix(".toml.tmp")
        tmp.write_text(preset_to_toml(preset), encoding="utf-8")
        tmp.replace(path)
    except OSError as exc:
        raise InputError(f"cannot write preset: {exc.strerror}", where=str(d)) from None
    return path


# ----------------------------------------------------------------------------- library
@dataclass
class PresetLibrary:
    presets: dict[str, Preset]
    notices: list[str]

    def get(self, name: str) -> Preset:
        if name not in self.presets:
            raise InputError(f"unknown preset {name!r}; available: {', '.join(sorted(self.presets))}", where="--preset")
        return self.presets[name]

    def names(self) -> list[str]:
        return list(self.presets)


def load_library(user_directory: str | Path | None = None, builtin_directory: str | Path = BUILTIN_DIR) -> PresetLibrary:
    """Built-in presets, then user presets (shadowing built-ins of the same name, with a notice). A broken
    user preset is skipped with a notice naming the file and the reason; a broken built-in one is an error."""
    presets: dict[str, Preset] = {}
    for path in sorted(Path(builtin_directory).glob("*.toml")):
        p = load_preset_file(path, "builtin")
        presets[p.name] = p
    notices = []
    udir = Path(user_directory) if user_directory is not None else user_dir()
    if udir.is_dir():
        for path in sorted(udir.glob("*.toml")):
            try:
                p = load_preset_file(path, "user")
            except InputError as exc:  # one broken file of the user's must not hide every other preset
                notices.append(f"skipped a broken user preset: {exc}")
                continue
            if p.name in presets and presets[p.name].origin == "builtin":
                notices.append(f"user preset '{p.name}' ({path}) shadows the built-in preset of the same name")
            presets[p.name] = p
    return PresetLibrary(presets, notices)
