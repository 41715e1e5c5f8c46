import numba
import numpy as np
import pytest


@pytest.fixture
def threads():
    """Run a block with a given numba thread count, restoring the previous count afterwards."""
    before = numba.get_num_threads()

    def set_threads(k: int) -> None:
        numba.set_num_threads(min(k, numba.config.NUMBA_NUM_THREADS))

    yield set_threads
    numba.set_num_threads(before)


def _plate_distance(bucket, x) -> np.ndarray:
    """Signed distance [m] of points ``x`` (k, 3) to the bucket's plates at its current pose, (k,)."""
    q = bucket.to_body(x)
    best = np.full(q.shape[0], np.inf)
    for box in bucket.boxes:
        excess = np.abs(q - box[:3]) - box[3:]
        outside = np.linalg.norm(np.maximum(excess, 0.0), axis=1)
        best = np.minimum(best, outside + np.minimum(excess.max(axis=1), 0.0))
    return best


@pytest.fixture
def plate_distance():
    """``f(bucket, x)``: signed distance of points to the bucket's plates (negative inside one)."""
    return _plate_distance
