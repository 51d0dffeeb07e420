"""Tests that run in whichever Blender this Python has as ``bpy`` (the version matrix)."""
