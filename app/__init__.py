"""ScanQC front ends (the CLI, the REST API, the web UI, reports, production). They adapt the library
(`scanqc.registration`) and compute nothing of their own.

A front end owns its process, so it sets one process-wide memory policy here: numpy's huge-page
advice off (``NUMPY_MADVISE_HUGEPAGE=0``) unless the user set that variable. With the advice on,
every large array numpy allocates asks the kernel for transparent huge pages; with the common
``defrag=madvise`` setting a fault then stalls in direct compaction whenever the page cache has
fragmented memory (after reading and writing big scans): a 10 M-point inspection takes far longer
(docs/benchmarks.md, "Ten million points").
Child processes (UI jobs, batch workers) inherit the variable.
"""

import os as _os
import sys as _sys

if "NUMPY_MADVISE_HUGEPAGE" not in _os.environ:
    _os.environ["NUMPY_MADVISE_HUGEPAGE"] = "0"
    if "numpy" in _sys.modules:  # imported before us (a test runner, a notebook): switch it at run time
        _mod = getattr(_sys.modules["numpy"], "_core", None) or getattr(_sys.modules["numpy"], "core", None)
        _set = getattr(getattr(_mod, "multiarray", None), "_set_madvise_hugepage", None)
        if _set is not None:
            _set(False)
