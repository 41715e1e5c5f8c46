import numpy as np
import pytest

from gran_env.rewards import (
    DUMP_REWARD_TERMS,
    LEVEL_REWARD_TERMS,
    TRENCH_REWARD_TERMS,
    dump_reward_terms,
    level_reward_terms,
    trench_reward_terms,
)
from gran_env.tasks import DumpTask, LevelTask, TrenchTask


def _m(bucket=0.0, dumped=0.0, spilled=0.0, progress=0.0):
    return {"mass_in_bucket": bucket, "mass_dumped": dumped, "mass_spilled": spilled, "load_progress": progress}


def test_terms_follow_the_documented_formula():
    terms = dump_reward_terms(_m(1.0, 0.0, 0.0), _m(0.5, 2.0, 0.25), np.array([1.0, 0.0, -1.0]), 4.0,
                              10.0, 2.0, 5.0, 0.3, 7.0, True)  # fmt: skip
    assert terms["reward_dump"] == pytest.approx(10.0 * 2.0 / 4.0)
    assert terms["reward_carry"] == pytest.approx(2.0 * -0.5 / 4.0)
    assert terms["reward_spill"] == pytest.approx(-5.0 * 0.25 / 4.0)
    assert terms["reward_effort"] == pytest.approx(-0.3 * 2.0 / 3.0)
    assert terms["reward_success"] == 7.0


def test_lifting_then_dumping_nets_only_the_dump_reward():
    a = np.zeros(3)
    lift = dump_reward_terms(_m(), _m(bucket=1.0), a, 1.0, 10.0, 2.0, 5.0, 0.0, 0.0, False)
    dump = dump_reward_terms(_m(bucket=1.0), _m(dumped=1.0), a, 1.0, 10.0, 2.0, 5.0, 0.0, 0.0, False)
    assert sum(lift.values()) + sum(dump.values()) == pytest.approx(10.0)


def test_progress_shaping_is_a_potential_difference():
    a = np.zeros(3)
    up = dump_reward_terms(_m(1.0, progress=0.2), _m(1.0, progress=0.7), a, 2.0, 0, 0, 0, 0, 0, False, 4.0)
    assert up["reward_progress"] == pytest.approx(4.0 * 0.5 / 2.0)
    back = dump_reward_terms(_m(1.0, progress=0.7), _m(1.0, progress=0.2), a, 2.0, 0, 0, 0, 0, 0, False, 4.0)
    assert up["reward_progress"] + back["reward_progress"] == pytest.approx(0.0)
    assert dump_reward_terms(_m(), _m(progress=1.0), a, 1.0, 0, 0, 0, 0, 0, False)["reward_progress"] == 0.0


def test_terms_are_the_declared_ones_in_order():
    terms = dump_reward_terms(_m(), _m(), np.zeros(3), 1.0, 1, 1, 1, 1, 1, False, 1)
    assert tuple(terms) == DUMP_REWARD_TERMS == DumpTask.reward_terms


def test_trench_terms_follow_the_documented_formula():
    before = {"trench_error": 0.8, "mass_in_bucket": 1.0}
    after = {"trench_error": 0.5, "mass_in_bucket": 2.0}
    terms = trench_reward_terms(before, after, np.array([0.5, -0.5, 0.0]), 4.0, 10.0, 2.0, 0.1, 7.0, True)
    assert tuple(terms) == TRENCH_REWARD_TERMS == TrenchTask.reward_terms
    assert terms["reward_error"] == pytest.approx(3.0)
    assert terms["reward_carry"] == pytest.approx(0.5)
    assert terms["reward_effort"] == pytest.approx(-0.1 / 6)
    assert terms["reward_success"] == 7.0


def test_level_terms_follow_the_documented_formula():
    before = {"level_error": 1.0, "spoil": 0.0}
    after = {"level_error": 0.75, "spoil": 0.5}
    terms = level_reward_terms(before, after, np.zeros(4), 2.0, 10.0, 4.0, 0.1, 7.0, False)
    assert tuple(terms) == LEVEL_REWARD_TERMS == LevelTask.reward_terms
    assert terms == {"reward_error": pytest.approx(2.5), "reward_spill": pytest.approx(-1.0), "reward_effort": 0.0,
                     "reward_success": 0.0}  # fmt: skip
