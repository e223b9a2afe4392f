"""Foundations every layer may use: configuration (``config``), random streams (``rng``),
interval statistics (``stats``), the Numba options (``jit``) and the user-facing error base
class (``errors``). Nothing here imports another riskrl package.
"""
