"""Meshes made and mended: fusion of posed scans into one surface (:mod:`.fusion`: TSDF, Poisson,
merge), repair into a closed surface (:mod:`.watertight`, pymeshlab) and splitting long triangles
(:mod:`.subdivide`).

May import: cloud/, kernels/, io/ and the library's root modules.
"""
