"""The add-on's code, one sub-package per layer (each imports only the layers below it):

``physics`` (layered transport, no skin or Blender knowledge) ← ``skin`` (chromophores, skin parameters,
spectra → RGB, presets) ← ``bake`` (Cycles' response and the fit of its random-walk inputs) ← ``studies``
(bench, accuracy, sampling) ← ``blender`` (properties, panel, scenes, Cycles probes; the only layer here that
imports :mod:`bpy`) ← ``cli``. The contract is checked by import-linter (``pyproject.toml``,
``tests/test_architecture.py``).
"""
