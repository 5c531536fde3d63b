"""scanqc.registration.kernels.jit: numba without scipy.linalg's start-up, and scipy.linalg whole as soon as it is
used."""

import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.slow  # fresh processes timing imports


def _run(code: str) -> str:
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_kernels_run_without_initialising_scipy_linalg_which_then_works_whole():
    out = _run("""
        import sys
        import numpy as np
        from scanqc.registration.kernels import order as _order
        _order.percentiles(np.arange(100.0), [50])          # a compiled kernel, loaded and run
        L = sys.modules["scipy.linalg"]
        print("deferred" if "eigh" not in vars(L) else "initialised")
        from scipy.linalg import solve, eigh                 # the package's own __init__ runs now
        import scipy.linalg
        x = solve(np.array([[2.0, 0], [0, 4.0]]), np.array([2.0, 8.0]))
        w = eigh(np.diag([3.0, 1.0]))[0]
        from scipy.spatial.transform import Rotation
        R = Rotation.from_euler("z", 90, degrees=True).as_matrix()
        print(x.tolist(), w.tolist(), round(float(R[1, 0]), 12), scipy.linalg.cython_blas.__name__,
              "solve" in dir(scipy.linalg), scipy.linalg is L)
    """)
    first, second = out.splitlines()
    assert first == "deferred"
    assert second == "[1.0, 2.0] [1.0, 3.0] 1.0 scipy.linalg.cython_blas True True"


def test_scipy_linalg_loaded_first_is_left_as_it_is():
    out = _run("""
        import sys
        import scipy.linalg
        import numpy as np
        from scanqc.registration.kernels import order as _order
        _order.percentiles(np.arange(10.0), [50])
        print(type(sys.modules["scipy.linalg"]).__name__, sys.modules["scipy.linalg"] is scipy.linalg)
    """)
    assert out == "module True"


def test_a_star_import_of_the_deferred_package_gets_all_its_names():
    out = _run("""
        import numpy as np
        from scanqc.registration.kernels import order as _order
        _order.percentiles(np.arange(10.0), [50])
        from scipy.linalg import *  # noqa: F403
        print(callable(eigh), callable(lu_factor), round(float(det(np.eye(3) * 2.0)), 9))  # noqa: F405
    """)
    assert out == "True True 8.0"
