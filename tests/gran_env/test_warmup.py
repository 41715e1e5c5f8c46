"""The first start's helper processes: their frame calls the solver kernels of an env step, with their types."""

import json
import subprocess
import sys
import textwrap

import numba
import pytest

from gran_env.config import ExcavationConfig
from gran_env.warmup import solver_compiled_ahead

#: Run in a fresh process (no kernel typed in memory yet): the warm-up frame, then an env reset and
#: step; print every solver kernel that the step needed a signature of that the frame had not made.
_NEW_SIGNATURES = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    from numba.core.registry import CPUDispatcher
    import sim.kernels.held, sim.kernels.neighbors, sim.kernels.pbd
    from gran_env.config import ExcavationConfig
    from gran_env.excavation_env import ExcavationEnv
    from gran_env.warmup import compile_step_kernels

    config = ExcavationConfig.from_dict(json.loads(sys.argv[1]))
    kernels = [k for m in (sim.kernels.held, sim.kernels.neighbors, sim.kernels.pbd)
               for k in vars(m).values() if isinstance(k, CPUDispatcher)]
    compile_step_kernels(config)
    warm = {k: set(k.signatures) for k in kernels}
    env = ExcavationEnv(config)
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.array([0.5, -1.0, 0.3], dtype=np.float32))
    print(sorted(k.py_func.__name__ for k in kernels if set(k.signatures) - warm[k]))
    """
)


def _new_signatures(config: dict) -> str:
    run = subprocess.run([sys.executable, "-c", _NEW_SIGNATURES, json.dumps(config)], capture_output=True, text=True,
                         timeout=600)  # fmt: skip
    assert run.returncode == 0, run.stderr
    return run.stdout.strip().splitlines()[-1]


def test_the_warmup_frame_types_every_solver_kernel_of_an_env_step():
    assert _new_signatures({}) == "[]"


def test_a_block_that_compiles_nothing_does_not_wait_for_the_helpers():
    notes = []
    with solver_compiled_ahead(ExcavationConfig(), notice=notes.append):
        pass
    assert notes == []


def test_a_block_that_compiles_waits_for_the_helpers_and_says_so():
    notes = []

    def fresh(x):
        return x + 1

    with solver_compiled_ahead(ExcavationConfig(), notice=notes.append):
        numba.njit(fresh)(1)  # a function no cache holds: compiled in the block
    assert len(notes) == 1 and "two more processes" in notes[0]


def test_a_failing_block_stops_the_helpers_and_raises():
    with pytest.raises(RuntimeError, match="reset failed"), solver_compiled_ahead(ExcavationConfig(), notice=print):
        raise RuntimeError("reset failed")
