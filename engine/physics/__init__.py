"""The DEM physics: the simulated state (scene: disks as arrays, walls, contact state), the
contact material and the servo, the numba kernels (contact law, neighbour lists, forces,
integration, the step), time stepping and the scripting API (dynamics), the equilibrium
criterion, specimens and the particles CSV, and particle breakage.

The bottom layer: it imports nothing of the engine outside this package (not protocol, io,
analysis or viz), so that the physics can be read, tested and timed on its own. Everything
in it counts in the engine identity (engine/identity.py).
"""
