"""Pairwise registration: FPFH descriptors (:mod:`.fpfh`), RANSAC on their matches (:mod:`.ransac`),
the global stage that proposes start poses (:mod:`.global_stage`: RANSAC, FGR) and the certified one
(:mod:`.certified`), and the align pipeline (:mod:`.pipeline`: prepare -> global -> ICP -> verify).

May import: cloud/, icp/, kernels/ and the library's root modules.
"""
