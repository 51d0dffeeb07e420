"""Registration of everything the add-on adds to Blender, and its removal (imported only inside Blender)."""

from __future__ import annotations

import sys

_CLI = {"handle": None}


def _classes():
    from ..operators import bake, export, presets, render
    from . import blender_panel, blender_props

    return (*blender_props.CLASSES, *bake.CLASSES, *presets.CLASSES, *render.CLASSES, *export.CLASSES,
            *blender_panel.CLASSES)


def _cli_handler(argv) -> int:
    """``blender -b -c multilayer_skin <profile|bake|render|presets|…> …`` mirrors the console script."""
    from .cli import main

    return main(list(argv))


def register() -> None:
    import bpy

    from . import blender_props

    for cls in _classes():
        bpy.utils.register_class(cls)
    blender_props.register()
    if hasattr(bpy.utils, "register_cli_command"):
        _CLI["handle"] = bpy.utils.register_cli_command("multilayer_skin", _cli_handler)


def unregister() -> None:
    import bpy

    from . import blender_props

    if _CLI["handle"] is not None:
        bpy.utils.unregister_cli_command(_CLI["handle"])
        _CLI["handle"] = None
    blender_props.unregister()
    for cls in reversed(_classes()):
        bpy.utils.unregister_class(cls)
