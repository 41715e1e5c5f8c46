"""The first start's warm-up: the helpers' frame and the grain warm-up type the kernels of a reset and its steps."""

import json
import subprocess
import sys
import textwrap

import numba
import pytest

import gran_env.warmup
from gran_env.config import ExcavationConfig
from gran_env.warmup import compile_kernels_ahead

#: Run in a fresh process (no kernel typed in memory yet): a warm-up, then an env reset and
#: steps; print every kernel of the given modules that they needed a signature of that the
#: warm-up had not made.
_NEW_SIGNATURES = textwrap.dedent(
    """
    import importlib, json, sys
    import numpy as np
    from numba.core.registry import CPUDispatcher
    import gran_env.warmup
    from gran_env.config import ExcavationConfig
    from gran_env.excavation_env import ExcavationEnv

    config = ExcavationConfig.from_dict(json.loads(sys.argv[1]))
    modules = [importlib.import_module(name) for name in sys.argv[3].split(",")]
    kernels = [k for m in modules for k in vars(m).values() if isinstance(k, CPUDispatcher)]
    getattr(gran_env.warmup, sys.argv[2])(config)
    warm = {k: set(k.signatures) for k in kernels}
    env = ExcavationEnv(config)
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.array([0.5, -1.0, 0.3], dtype=np.float32))
    print(sorted(k.py_func.__name__ for k in kernels if set(k.signatures) - warm[k]))
    """
)
_SOLVER = "sim.kernels.held,sim.kernels.neighbors,sim.kernels.pbd"


def _new_signatures(config: dict, warmup: str = "compile_step_kernels", modules: str = _SOLVER) -> str:
    run = subprocess.run([sys.executable, "-c", _NEW_SIGNATURES, json.dumps(config), warmup, modules],
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert run.returncode == 0, run.stderr
    return run.stdout.strip().splitlines()[-1]


def test_the_warmup_frame_types_every_solver_kernel_of_an_env_step():
    assert _new_signatures({}) == "[]"


def test_the_grain_warmup_types_the_grain_kernels_of_a_reset_and_its_first_steps():
    # permute_grains first runs at the grains' eighth update, after these steps
    assert _new_signatures({}, "compile_grain_kernels", "sim.kernels.upsample") == "[]"


def test_a_warm_cache_does_not_wait_for_the_helpers():
    notes = []
    compile_kernels_ahead(ExcavationConfig(), notice=notes.append)
    assert notes == []


def test_a_warmup_that_compiles_waits_for_the_helpers_and_says_so(monkeypatch):
    notes = []

    def fresh(x):
        return x + 1

    def compile_fresh(config):
        numba.njit(fresh)(1)  # a function no cache holds: compiled in the warm-up

    monkeypatch.setattr(gran_env.warmup, "compile_grain_kernels", compile_fresh)
    compile_kernels_ahead(ExcavationConfig(), notice=notes.append)
    assert len(notes) == 1 and "two more processes" in notes[0]


def test_a_failing_warmup_stops_the_helpers_and_raises(monkeypatch):
    def fail(config):
        raise RuntimeError("warm-up failed")

    monkeypatch.setattr(gran_env.warmup, "compile_grain_kernels", fail)
    with pytest.raises(RuntimeError, match="warm-up failed"):
        compile_kernels_ahead(ExcavationConfig(), notice=print)
