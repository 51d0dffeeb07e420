"""Multilayer Skin: layered skin subsurface scattering for Blender/Cycles.

This file only registers and unregisters the Blender extension. Blender
imports the package as ``bl_ext.<repo>.multilayer_skin``; outside Blender it is
the Python package ``multilayer_skin`` (the physics lives in ``addon/`` and
never imports :mod:`bpy` at module level).
"""


def register() -> None:
    """Register the add-on's classes and properties (Blender only)."""
    from .addon import blender_registration

    blender_registration.register()


def unregister() -> None:
    """Remove everything :func:`register` added."""
    from .addon import blender_registration

    blender_registration.unregister()
