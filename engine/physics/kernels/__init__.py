"""Numba kernels over the structure-of-arrays state. Python never loops over particles."""
