"""riskrl: chance-constrained motion planning with reinforcement learning."""

__version__ = "0.1.0"
