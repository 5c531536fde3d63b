"""Feature inspection: the B-rep's faces grouped into features and measured on the scan, datum frames,
GD&T per ASME Y14.5 and the drawing's sizes, each judged with its uncertainty and decision rule.

May import: fit/ (least squares, minimum zones), cad/ (B-rep faces, exact surfaces, PMI), kernels/ and the
library's root modules; inspection/ calls it, never the other way.
"""
