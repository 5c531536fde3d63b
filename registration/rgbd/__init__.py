"""RGB-D sequences to camera poses and a coloured mesh: the steps (:mod:`.track`: colored-ICP
odometry, the keyframe pose graph, fusion) and the reconstruction that runs them
(:mod:`.reconstruct`, ``scanqc rgbd``).

May import: io/, icp/, cloud/, mesh/, kernels/ and the library's root modules.
"""
