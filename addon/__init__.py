"""Blender-free core of Multilayer Skin: physics, spectra, presets, CLI.

Nothing in this package imports :mod:`bpy` at module level, so it runs in
plain Python (``pip install .``) as well as inside Blender.
"""
