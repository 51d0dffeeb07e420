"""Blender registration of the add-on's classes (imported by the root ``__init__`` only inside Blender)."""

from __future__ import annotations

#: Classes registered in order and unregistered in reverse. Filled as the
#: Blender-facing modules land (properties, panel, operators).
CLASSES: list[type] = []


def register() -> None:
    import bpy

    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister() -> None:
    import bpy

    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
