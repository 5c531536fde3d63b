"""No command pays a numba compile after installation: the kernels load from the cache, also where
the package is read-only (a system install), from the cache files shipped beside it."""

import json
import os
import shutil
import subprocess
import sys

import pytest

from .conftest import ROOT

pytestmark = pytest.mark.slow  # fresh processes, a read-only install

WARM = (
    "import json, scanqc.registration; from scanqc.registration.warm import warm; "
    "print(json.dumps(dict(warm(), file=scanqc.registration.__file__)))"
)


def _misses(cwd, env=None, user=None) -> dict:
    cmd = [sys.executable, "-c", WARM]
    if user is not None:
        cmd = ["setpriv", f"--reuid={user}", f"--regid={user}", "--clear-groups", *cmd]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, env=env, timeout=600)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_a_fresh_process_compiles_nothing():
    _misses(ROOT)  # what setup.sh does after installing (compiles only if a kernel changed since)
    d = _misses(ROOT)
    assert d.pop("file").startswith(str(ROOT)) and set(d.values()) == {0}


@pytest.fixture
def shared_tmp():
    """A folder another user can enter (pytest's own are private to their owner)."""
    import tempfile
    from pathlib import Path

    d = Path(tempfile.mkdtemp(prefix="scanqc-ro-", dir="/tmp"))
    os.chmod(d, 0o755)
    yield d
    shutil.rmtree(d, ignore_errors=True)


@pytest.mark.parametrize("home_mode", [0o777, 0o555], ids=["user-cache", "no-writable-cache"])
def test_a_read_only_install_still_finds_its_compiled_kernels(shared_tmp, home_mode):
    """The package copied (with its __pycache__) where the running user cannot write: numba would
    fall back to that user's empty cache folder and compile (or, with no writable cache folder at
    all, refuse to import the kernels); the shipped files are found instead."""
    _misses(ROOT)
    tmp_path = shared_tmp
    site = tmp_path / "site"
    shutil.copytree(ROOT / "registration", site / "scanqc" / "registration", copy_function=shutil.copy2)
    home = tmp_path / "home"
    home.mkdir()
    os.chmod(home, home_mode)
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(PYTHONPATH=str(site), HOME=str(home), XDG_CACHE_HOME=str(home / "cache"), PYTHONDONTWRITEBYTECODE="1")
    if os.getuid() == 0:  # root writes anywhere: run as nobody, for whom the copy is read-only
        if shutil.which("setpriv") is None:
            pytest.skip("setpriv is needed to drop root for this test")
        user = 65534
    else:
        for d, _, _files in os.walk(site):
            os.chmod(d, 0o555)
        user = None
    d = _misses(tmp_path, env, user)
    assert d.pop("file").startswith(str(site))  # the read-only copy ran, not the checkout
    assert set(d.values()) == {0}
    if home_mode == 0o777:
        assert any((home / "cache").rglob("nearest.*.nbi"))  # they were copied where numba looks
