import dataclasses

import numpy as np
import pytest

from sim import SimParams


def test_defaults_are_valid_and_derived_values():
    p = SimParams()
    assert p.dt == pytest.approx(p.frame_dt / p.substeps)
    assert p.base_mass > 0


@pytest.mark.parametrize(
    ("field", "value"),
    [("substeps", 0), ("iterations", 100), ("radius", 0.0), ("relaxation", 2.5), ("frame_dt", -1.0),
     ("friction_static", -0.1), ("density", float("nan")), ("max_neighbors", 4)],
)
def test_out_of_range_raises_naming_field_value_and_range(field, value):
    with pytest.raises(ValueError) as err:
        SimParams(**{field: value})
    msg = str(err.value)
    assert field in msg and "allowed" in msg


def test_wrong_type_raises_value_error_naming_field_value_and_type():
    with pytest.raises(ValueError, match=r"substeps = 2\.5 \(float\); expected an int"):
        SimParams(substeps=2.5)
    with pytest.raises(ValueError, match=r"radius = 'big' \(str\); expected a number"):
        SimParams(radius="big")
    with pytest.raises(ValueError, match=r"iterations = True \(bool\); expected an int"):
        SimParams(iterations=True)
    with pytest.raises(ValueError, match=r"adaptive = 1 \(int\); expected a bool"):
        SimParams(adaptive=1)


def test_numpy_scalars_are_accepted_as_python_numbers():
    p = SimParams(substeps=np.int64(3), radius=np.float32(0.03), density=np.int32(1500), adaptive=np.bool_(True))
    assert p == SimParams(substeps=3, radius=float(np.float32(0.03)), density=1500, adaptive=True)
    assert type(p.substeps) is int and type(p.radius) is float and type(p.density) is int
    assert type(p.adaptive) is bool
    with pytest.raises(ValueError, match="substeps"):
        SimParams(substeps=np.float64(3.0))
    with pytest.raises(ValueError, match="substeps"):
        SimParams(substeps=np.int64(0))


def test_kinetic_above_static_is_rejected():
    with pytest.raises(ValueError, match="friction_kinetic"):
        SimParams(friction_static=0.3, friction_kinetic=0.5)
    with pytest.raises(ValueError, match="bucket_friction_kinetic"):
        SimParams(bucket_friction_static=0.1, bucket_friction_kinetic=0.2)


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        SimParams().radius = 1.0
