"""Packaging: the sdist carries what a checkout needs, and builds a wheel whose tests pass outside the checkout."""

import os
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd, cwd, **env):
    """Run ``cmd`` in ``cwd`` with ``env`` added; the completed process (output kept), failing on a non-zero exit."""
    done = subprocess.run([str(c) for c in cmd], cwd=cwd, env={**os.environ, **env}, capture_output=True, text=True,
                          timeout=1800)  # fmt: skip
    assert done.returncode == 0, f"{cmd} exited {done.returncode}:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done


@pytest.mark.slow
def test_the_sdist_builds_a_wheel_whose_fast_tests_pass_against_the_installed_wheel(tmp_path):
    _run([sys.executable, "-m", "build", "--sdist", "--no-isolation", "--outdir", tmp_path / "dist", ROOT], ROOT)
    (sdist,) = (tmp_path / "dist").glob("gran_env-*.tar.gz")
    with tarfile.open(sdist) as tar:
        tar.extractall(tmp_path / "src", filter="data")
    (src,) = (tmp_path / "src").iterdir()
    for part in ("LICENSE", "README.md", "tests/conftest.py", "examples/train_ppo.py", "hyperparams/ppo.yml",
                 "docs/method.md"):  # fmt: skip
        assert (src / part).is_file(), f"the sdist lacks {part}"
    assert not list(src.rglob("*.nbi")) and not list(src.rglob("__pycache__")), "the sdist carries caches"

    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-w", tmp_path / "wheel", src],
         tmp_path)  # fmt: skip
    (wheel,) = (tmp_path / "wheel").glob("gran_env-*.whl")
    site = tmp_path / "site"
    _run([sys.executable, "-m", "pip", "install", "--no-deps", "--target", site, wheel], tmp_path)

    # -P: the working directory (the sdist, with its sources) is not on sys.path, so the wheel is what imports
    where = _run([sys.executable, "-P", "-c", "import sim, gran_env; print(sim.__file__, gran_env.__file__)"], src,
                 PYTHONPATH=site)  # fmt: skip
    assert all(Path(f).is_relative_to(site) for f in where.stdout.split()), where.stdout
    cli = _run([site / "bin" / "gran-env", "--help"], tmp_path, PYTHONPATH=site)
    assert "usage" in cli.stdout.lower()
    tests = _run([sys.executable, "-P", "-m", "pytest", "-q", "-x", "-m", "not slow", "-p", "no:cacheprovider"], src,
                 PYTHONPATH=site)  # fmt: skip
    assert " passed" in tests.stdout and "failed" not in tests.stdout
