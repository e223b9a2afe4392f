"""Learning and estimation kernels (Numba), each with a thin validating Python wrapper.

Every kernel runs many independent runs -- one (eta, seed) pair each -- in one call, parallel
over runs with ``prange``; run ``r`` owns row ``r`` of every array it touches, including its
random stream ``rng[r]``, so results are bit-identical for any thread count.
"""
