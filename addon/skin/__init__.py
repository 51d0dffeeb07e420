"""Skin as a stack: chromophore spectra, skin parameters → per-layer coefficients, spectra → working RGB, presets.

Imports only :mod:`..physics` (and :mod:`..errors`).
"""
