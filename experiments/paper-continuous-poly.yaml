# The paper's continuous world with the polynomial features [1, x1, x2, x1*x2] per action
# (eq. 19, 16 weights), which the paper reports to diverge. riskrl stops a run whose weights
# become non-finite or exceed train.max_weight, flags it `diverged` in train.csv and
# risk_summary.csv, and warns in one line.
# Measured (docs/continuous-results.md): with the paper's decreasing step size the weights stay
# bounded (max |w| ~ 150) but the values never fit and the greedy policies fail; with a constant
# step size of 1 (experiments/continuous-poly-step1.yaml) the weights blow up and runs stop.
name: paper-continuous-poly
env:
  type: continuous
  box: [0.1, 0.1, 0.7, 0.7]
  obstacles: [[0.2, 0.2, 0.4, 0.6]]
  goals: [[0.2, 0.1, 0.3, 0.2]]
  start: [0.25, 0.65]
  step: [0.1, 0.1]
  noise_std: 0.0223606797749979
  collision: endpoint
features: {type: poly}
rewards: {step_cost: 1.0, goal_reward: 5.0, eta: [15, 70]}
train: {algorithm: sarsa, episodes: 100000, seeds: 10, seed: 0, gamma: 1.0,
        schedule: {type: harmonic, every: 1000, offset: 1}, max_steps: 1000, log_every: 100,
        max_weight: 1.0e+6}
risk: {episodes: 100000, max_steps: 100, timeout: fail, mc_episodes: 100000, log_every: 100}
