import dataclasses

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


def test_wrong_type_raises_type_error():
    with pytest.raises(TypeError, match="substeps"):
        SimParams(substeps=2.5)
    with pytest.raises(TypeError, match="radius"):
        SimParams(radius="big")


def test_kinetic_above_static_is_rejected():
    with pytest.raises(ValueError, match="friction_kinetic"):
        SimParams(friction_static=0.3, friction_kinetic=0.5)
    with pytest.raises(ValueError, match="bucket_friction_kinetic"):
        SimParams(bucket_friction_static=0.1, bucket_friction_kinetic=0.2)


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        SimParams().radius = 1.0
