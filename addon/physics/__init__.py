"""Physics of layered turbid media: R(r), T(r) and totals of a stack of slabs (mm, 1/mm).

Knows nothing of skin, colour or Blender. Every model sits behind one interface (:mod:`.models`).
"""
