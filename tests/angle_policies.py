"""Heading-angle policies (states (n, 2) -> angles (n,), radians) for tests/test_angle_policies.py
(``riskrl evaluate`` / ``certify`` of ``env.actions: {type: continuous}`` worlds)."""

from __future__ import annotations

import math

import numpy as np

GOAL = (0.95, 0.5)  # the centre of CORRIDOR's goal (tests/test_angle_policies.py)


def to_goal(states):
    """Head for the goal's centre from every state."""
    return np.arctan2(GOAL[1] - states[:, 1], GOAL[0] - states[:, 0])


def east(states):
    return np.zeros(len(states))


def north(states):
    return np.full(len(states), math.pi / 2)


def west(states):
    return np.full(len(states), math.pi)  # wrapped to -pi


def south(states):
    return np.full(len(states), -math.pi / 2)


def east_column(states):
    """(n, 1), as a Box((1,)) agent's predict returns."""
    return np.zeros((len(states), 1))


def east_plus_two_pi(states):
    return np.full(len(states), 2 * math.pi)


def with_speed(states):
    return np.zeros((len(states), 2))


def nan_at_start(states):
    out = np.zeros(len(states))
    out[0] = np.nan
    return out


def text(states):
    return np.array(["east"] * len(states))


def compass_east(states):
    """The compass world's E (index 3) at every state."""
    return np.full(len(states), 3, dtype=np.int64)


def compass(k):
    return lambda states: np.full(len(states), k, dtype=np.int64)


compass_0, compass_1, compass_2, compass_3 = (compass(k) for k in range(4))


def around(states):
    """quick-continuous-ac.yaml's world: west along the top, south down the west side of the
    obstacle, south-east into the goal (the README's callable / lattice comparison)."""
    x, y = states[:, 0], states[:, 1]
    out = np.full(len(x), -np.pi / 2)
    out[(y > 0.6) & (x > 0.15)] = np.pi
    out[(y <= 0.25) & (x < 0.2)] = -np.pi / 4
    return out


# A speed factor (env.actions: {type: continuous, speed: true}): (n, 2) (angle, speed) outputs.


def east_full_speed(states):
    """East at speed 1: the world without speed's ``east``, move for move."""
    return np.column_stack([np.zeros(len(states)), np.ones(len(states))])


def to_goal_half_speed(states):
    return np.column_stack([to_goal(states), np.full(len(states), 0.5)])


def speed_too_high(states):
    out = east_full_speed(states)
    out[-1, 1] = 1.5
    return out


def speed_nan(states):
    out = east_full_speed(states)
    out[0, 1] = np.nan
    return out
