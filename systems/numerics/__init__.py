"""Dense linear algebra once: scalar-generic (linalg), numba kernels (compiled), decorators."""
