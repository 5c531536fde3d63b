"""Primitive fits: least squares (:mod:`.lsq`: lines, planes, circles, spheres, cylinders, cones, with
their parameters' standard uncertainties) and minimum zones (:mod:`.zone`: Chebyshev fits by linear
programming, the form values of ASME Y14.5 / ISO 1101).

May import: the library's root modules (errors) and numpy / SciPy; nothing else of the library.
"""
