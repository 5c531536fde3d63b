"""Compiled inner loops and the native back ends, with no pipeline logic: numba kernels (exact
nearest triangles on a grid, a BVH, order statistics, clustering, rasters, moving rows, point
spacing), the C kernels of :mod:`.native` (FPFH, normals), the one Open3D import (:mod:`.o3d`), BLAS
threads (:mod:`.blas`) and native libraries kept quiet (:mod:`.quiet`).

May import: numpy, numba, Open3D, and :mod:`scanqc.registration.errors`; nothing else of the library.
"""
