"""Stitching many scans into one model, as stages with frozen results (see :mod:`.stitch`):

- :mod:`.inputs`  names, validation, deduplication, one voxel for all (``ScanSet``, ``Scales``)
- :mod:`.pairs`   FPFH similarity, candidate pairs, the book of pairwise registrations (``Pairwise``)
- :mod:`.tree`    components, maximum spanning tree, cycle check, placement (``Placement``)
- :mod:`.confirm` every tree edge and every scan confirmed at the finest level by the trust rule
- :mod:`.graph`   Open3D pose graph with line-process pruning and the residual check (``GraphStage``)
- :mod:`.refine`  joint multi-view ICP over every overlapping pair (``RefineStage``)
- :mod:`.fuse`    posed scans, merged cloud, TSDF / Poisson (``FusionStage``)
- :mod:`.report`  per-pair and per-scan reports; :mod:`.results` the result types

May import: pairwise/, icp/, cloud/, mesh/ (fusion), io/, kernels/ and the library's root modules.
"""

from scanqc.registration.multiview.results import ScanReport, StitchEdge, StitchResult
from scanqc.registration.multiview.stitch import stitch, stitch_files

__all__ = ["ScanReport", "StitchEdge", "StitchResult", "stitch", "stitch_files"]
