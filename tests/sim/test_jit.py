"""``sim._jit``: kernels are cached on disk where a cache folder is writable, and ``sim`` still
imports and runs where none is (a read-only install and home)."""

import ctypes
import os
import pathlib
import shutil
import stat
import subprocess
import sys
import tempfile

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]

#: imports the copy of ``sim``, checks its folder is really read-only, runs one kernel
PROBE = """
import os, sys, warnings, pathlib
here = pathlib.Path(os.environ["PROBE_SITE"])
try:
    (here / "sim" / "kernels" / "probe.txt").write_text("x")
    raise SystemExit("the package folder is writable: the test did not set up a read-only install")
except OSError:
    pass
with warnings.catch_warnings(record=True) as record:
    warnings.simplefilter("always")
    import numpy as np
    import sim
    from sim.kernels import pbd
assert pathlib.Path(sim.__file__).is_relative_to(here), sim.__file__
assert pbd.all_finite(np.zeros((2, 3)), 2) and not pbd.all_finite(np.full((1, 3), np.nan), 1)
print("WARNINGS", [str(w.message) for w in record if issubclass(w.category, RuntimeWarning)])
"""

PR_CAPBSET_DROP = 24
CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH = 1, 2


def _drop_dac_capabilities() -> None:
    """In the child before exec: root then obeys file permission bits like any user."""
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH):
        if libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP) failed")


def _read_only_tree(path: pathlib.Path) -> None:
    for dirpath, _, filenames in os.walk(path):
        for name in filenames:
            os.chmod(os.path.join(dirpath, name), stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH)
    for dirpath, _, _ in os.walk(path, topdown=False):
        os.chmod(dirpath, 0o555)


@pytest.fixture
def read_only_install():
    """A copy of ``sim`` in a read-only folder and a read-only home; yields (site, home)."""
    base = pathlib.Path(tempfile.mkdtemp(prefix="sim-ro-"))
    site, home = base / "site", base / "home"
    shutil.copytree(ROOT / "sim", site / "sim", ignore=shutil.ignore_patterns("__pycache__", "*.nb[ic]"))
    home.mkdir()
    _read_only_tree(site)
    os.chmod(home, 0o555)
    yield site, home
    for dirpath, _, _ in os.walk(base):
        os.chmod(dirpath, 0o755)
    shutil.rmtree(base)


def _run_probe(site: pathlib.Path, home: pathlib.Path, **extra_env) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME", "PYTHONPATH")}
    env.update(HOME=str(home), PYTHONPATH=str(site), PROBE_SITE=str(site), PYTHONDONTWRITEBYTECODE="1", **extra_env)
    preexec = _drop_dac_capabilities if os.geteuid() == 0 else None
    return subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env, cwd=str(home),
                          preexec_fn=preexec, timeout=300)  # fmt: skip


def test_read_only_install_imports_and_runs_without_a_cache(read_only_install):
    site, home = read_only_install
    res = _run_probe(site, home)
    assert res.returncode == 0, res.stderr[-3000:] + res.stdout[-1000:]
    warned = res.stdout.split("WARNINGS", 1)[1]
    assert "NUMBA_CACHE_DIR" in warned and "compiled in every process" in warned


def test_read_only_install_caches_in_numba_cache_dir(read_only_install, tmp_path):
    site, home = read_only_install
    cache = tmp_path / "numba-cache"
    res = _run_probe(site, home, NUMBA_CACHE_DIR=str(cache))
    assert res.returncode == 0, res.stderr[-3000:] + res.stdout[-1000:]
    assert res.stdout.split("WARNINGS", 1)[1].strip() == "[]"
    assert any(p.name.startswith("pbd.all_finite") for p in cache.rglob("*.nbi"))


#: a short piling run with grains; prints a digest of its snapshot
DIGEST = """
import hashlib
import sim
s = sim.scenes.build("piling", seed=3, scale=0.15, hr_per_lr=4)
s.step(90)
snap = s.snapshot()
h = hashlib.sha256()
for key in sorted(snap):
    h.update(key.encode())
    h.update(snap[key].tobytes())
print("DIGEST", h.hexdigest(), s.state.n, s.hr.n)
"""


@pytest.mark.slow
def test_cached_kernels_compute_what_freshly_compiled_ones_do(tmp_path):
    """The first process compiles every kernel into an empty cache, the second loads them: same bits."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache"), "PYTHONPATH": str(ROOT)}
    digests = []
    for _ in range(2):
        res = subprocess.run([sys.executable, "-c", DIGEST], capture_output=True, text=True, env=env, cwd=tmp_path)
        assert res.returncode == 0, res.stderr
        digests.append(res.stdout.split("DIGEST")[1].split())
    assert list((tmp_path / "numba-cache").rglob("*.nbc")), "the first run wrote no cache"
    assert digests[0] == digests[1]
