"""CAD parts as B-reps: STEP read through OpenCascade with its faces, exact surfaces and PMI.

May import: fit/ (the mesh segmentation's primitive fits), kernels/ (native readers kept quiet) and the library's
root modules.
"""
