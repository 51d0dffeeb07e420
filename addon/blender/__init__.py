"""Blender-facing code: material properties, panel, the shared material-bake step, the comparison scene, the
headless render job and the Cycles measurement harness. The only layer of ``addon`` that imports :mod:`bpy`
(at module level in the UI modules, inside functions in the headless ones)."""
