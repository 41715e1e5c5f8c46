"""Pure numba kernels: they take numpy arrays and scalars only, and write only to their outputs."""
