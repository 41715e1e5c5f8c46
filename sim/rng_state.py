"""Plain-array codec of a ``numpy.random.Generator``'s state (PCG64 bit generator only).

The state is four integers: the PCG64 ``state`` and ``inc`` (128-bit, so stored as decimal
text) and the buffered ``has_uint32`` and ``uinteger``. Two layouts hold them, both numpy
arrays without pickle: :func:`encode` (the simulator snapshot's ``rng_state`` / ``rng_extra``)
and :func:`encode_text` (one (4,) text array).
"""

from __future__ import annotations

import numpy as np


def _words(rng: np.random.Generator) -> tuple[int, int, int, int]:
    st = rng.bit_generator.state
    return st["state"]["state"], st["state"]["inc"], st["has_uint32"], st["uinteger"]


def _set_words(rng: np.random.Generator, state, inc, has_uint32, uinteger) -> None:
    st = rng.bit_generator.state
    st["state"]["state"], st["state"]["inc"] = int(state), int(inc)
    st["has_uint32"], st["uinteger"] = int(has_uint32), int(uinteger)
    rng.bit_generator.state = st


def encode(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The state of ``rng`` as ``rng_state`` ((2,) text: state, inc) and ``rng_extra`` ((2,) int64)."""
    state, inc, has_uint32, uinteger = _words(rng)
    return {
        "rng_state": np.array([state, inc], dtype=object).astype(str),
        "rng_extra": np.array([has_uint32, uinteger], dtype=np.int64),
    }


def decode_into(rng: np.random.Generator, arrays) -> None:
    """Set the state of ``rng`` from the ``rng_state`` and ``rng_extra`` entries of :func:`encode`.

    Raises:
        KeyError: an entry is missing. ValueError, TypeError, IndexError: an entry is malformed.
    """
    state, inc = arrays["rng_state"][0], arrays["rng_state"][1]
    has_uint32, uinteger = arrays["rng_extra"]
    _set_words(rng, state, inc, has_uint32, uinteger)


def encode_text(rng: np.random.Generator) -> np.ndarray:
    """The state of ``rng`` as a (4,) text array: state, inc, has_uint32, uinteger (decimal)."""
    return np.array([str(w) for w in _words(rng)])


def decode_text_into(rng: np.random.Generator, text) -> None:
    """Set the state of ``rng`` from :func:`encode_text` output.

    Raises:
        ValueError, TypeError, IndexError: ``text`` is malformed.
    """
    words = [str(w) for w in np.asarray(text).tolist()]
    _set_words(rng, words[0], words[1], words[2], words[3])
