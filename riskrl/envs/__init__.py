"""Environments as model data (arrays) plus the Numba step functions that use them."""
