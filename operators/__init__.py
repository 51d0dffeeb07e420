"""Operators of the Blender add-on (Blender-facing; bpy imported inside functions)."""
