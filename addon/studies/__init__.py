"""Measurements of the models: speed against error (bench), error against the Monte Carlo (accuracy),
spectral sampling cost. Blender-free."""
