"""Point clouds as the stages see them: nearest-neighbour search (:mod:`.neighbors`: the KD-tree
every stage shares), normals (:mod:`.normals`), colour gradients (:mod:`.colors`), preprocessing
(:mod:`.preprocess`: finite filter, spacing, voxel grid, outliers, units guess) and one resolution of a
cloud (:mod:`.level`: points, tree, normals).

May import: :mod:`scanqc.registration.kernels` and the library's root modules.
"""
