"""From a layered profile to Cycles' random-walk inputs: Cycles' measured response, the lobe fit, the bake,
the melanin/hemoglobin lookups and the Gaussian export. Blender-free (the node group is written by
:mod:`multilayer_skin.nodes`)."""
