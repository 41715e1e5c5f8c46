import numpy as np
import pytest

from sim import rng_state


def _drawn(seed=7):
    rng = np.random.default_rng(seed)
    rng.random(3)
    rng.integers(0, 10, dtype=np.int32)  # leaves a buffered uint32
    return rng


@pytest.mark.parametrize("layout", ["arrays", "text"])
def test_round_trip_continues_the_stream(layout):
    rng = _drawn()
    saved = rng_state.encode(rng) if layout == "arrays" else rng_state.encode_text(rng)
    expected = rng.random(5), rng.integers(0, 10, 4, dtype=np.int32)
    other = np.random.default_rng(0)
    if layout == "arrays":
        rng_state.decode_into(other, saved)
    else:
        rng_state.decode_text_into(other, saved)
    np.testing.assert_array_equal(other.random(5), expected[0])
    np.testing.assert_array_equal(other.integers(0, 10, 4, dtype=np.int32), expected[1])


def test_layouts_hold_plain_arrays_of_the_four_words():
    rng = _drawn()
    st = rng.bit_generator.state
    words = [st["state"]["state"], st["state"]["inc"], st["has_uint32"], st["uinteger"]]
    arrays = rng_state.encode(rng)
    assert sorted(arrays) == ["rng_extra", "rng_state"]
    assert arrays["rng_state"].dtype.kind == "U" and arrays["rng_extra"].dtype == np.int64
    assert [int(w) for w in arrays["rng_state"]] + arrays["rng_extra"].tolist() == words
    text = rng_state.encode_text(rng)
    assert text.shape == (4,) and text.dtype.kind == "U" and [int(w) for w in text] == words


def test_malformed_input_raises():
    rng = np.random.default_rng(0)
    with pytest.raises(KeyError):
        rng_state.decode_into(rng, {"rng_state": np.array(["1", "3"])})
    with pytest.raises(ValueError):
        rng_state.decode_text_into(rng, np.array(["x", "1", "0", "0"]))
    with pytest.raises(IndexError):
        rng_state.decode_text_into(rng, np.array(["1", "3"]))
