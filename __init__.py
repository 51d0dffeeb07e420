"""Multilayer Skin: layered skin subsurface scattering for Blender/Cycles.

This file only registers and unregisters the Blender extension. Blender
imports the package as ``bl_ext.<repo>.multilayer_skin``; outside Blender it is
the Python package ``multilayer_skin``. The code lives in ``addon/`` (one
sub-package per layer, see its docstring), ``operators/`` and ``nodes/``;
nothing outside the Blender-facing layers imports :mod:`bpy` at module level.
"""

from __future__ import annotations

_CLI = {"handle": None}


def _classes():
    from .addon.blender import panel, props
    from .operators import bake, colour, export, plan, presets, render

    return (*props.CLASSES, *bake.CLASSES, *presets.CLASSES, *render.CLASSES, *export.CLASSES, *colour.CLASSES,
            *plan.CLASSES, *panel.CLASSES)


def _cli_handler(argv) -> int:
    """``blender -b -c multilayer_skin <profile|bake|render|presets|…> …`` mirrors the console script."""
    from .addon.cli import main

    return main(list(argv))


def register() -> None:
    """Register the add-on's classes, properties and command-line command (Blender only)."""
    import bpy

    from .addon.blender import props

    for cls in _classes():
        bpy.utils.register_class(cls)
    props.register()
    if hasattr(bpy.utils, "register_cli_command"):
        _CLI["handle"] = bpy.utils.register_cli_command("multilayer_skin", _cli_handler)


def unregister() -> None:
    """Remove everything :func:`register` added."""
    import bpy

    from .addon.blender import props

    if _CLI["handle"] is not None:
        bpy.utils.unregister_cli_command(_CLI["handle"])
        _CLI["handle"] = None
    props.unregister()
    for cls in reversed(_classes()):
        bpy.utils.unregister_class(cls)
