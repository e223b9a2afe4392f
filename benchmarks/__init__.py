"""`make bench`: throughput of the kernels against the plain-Python references, in one run."""
