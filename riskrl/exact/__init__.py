"""Exact answers where the model is known: value iteration, exact P_fail, constrained optimum."""
