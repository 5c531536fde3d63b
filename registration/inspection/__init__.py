"""Inspecting a scan against its CAD: what is asked (:mod:`.config`), the best fit of the scan to the
CAD's surface with its symmetry search (:mod:`.fit`), signed deviations and their statistics
(:mod:`.deviation`), sections (:mod:`.section`), flexible parts (:mod:`.flexible`), and the pipeline
that runs them (:mod:`.pipeline`: units -> fit -> deviations -> verdict, GD&T when the CAD has PMI).

May import: pairwise/, icp/, cloud/, cad/, gdt/, kernels/ and the library's root modules.
"""
