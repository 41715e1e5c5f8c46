import numba
import pytest


@pytest.fixture
def threads():
    """Run a block with a given numba thread count, restoring the previous count afterwards."""
    before = numba.get_num_threads()

    def set_threads(k: int) -> None:
        numba.set_num_threads(min(k, numba.config.NUMBA_NUM_THREADS))

    yield set_threads
    numba.set_num_threads(before)
