"""Scalar-generic dense linear algebra and the numba decorators of the kernels."""
