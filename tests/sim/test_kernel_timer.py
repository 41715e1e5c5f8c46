"""The kernel timer: it counts and times the kernels the simulator calls, changes no result, and restores them."""

import numpy as np
from numba.core.registry import CPUDispatcher

import sim
import sim.solver
from sim.kernel_timer import KernelTimer


def _scene():
    return sim.scenes.build("piling", scale=0.02)


def test_the_timer_counts_every_call_and_changes_no_result():
    timed, plain = _scene(), _scene()
    with KernelTimer() as timer:
        timed.step(2)
    plain.step(2)
    substeps = 2 * timed.params.substeps
    assert timer.calls["predict"] == substeps and timer.calls["update_velocities"] == substeps
    assert timer.seconds["solve_iterations"] > 0.0
    assert np.array_equal(timed.state.x[: timed.state.n], plain.state.x[: plain.state.n])
    per_frame = timer.per(2)
    assert per_frame["predict"]["calls"] == timed.params.substeps
    assert list(per_frame) == sorted(per_frame, key=lambda name: -per_frame[name]["ms"])


def test_the_timer_puts_the_kernels_back_on_exit():
    before = sim.solver.solve_iterations
    with KernelTimer():
        assert not isinstance(sim.solver.solve_iterations, CPUDispatcher)
    assert sim.solver.solve_iterations is before


def test_clear_forgets_the_warm_up():
    s = _scene()
    with KernelTimer() as timer:
        s.step(1)
        timer.clear()
        assert timer.calls == {} and timer.seconds == {}
        s.step(1)
    assert timer.calls["predict"] == s.params.substeps
