# Polynomial features with a constant step size alpha = epsilon = 1: the semi-gradient updates
# overshoot (alpha * |x(s)|^2 reaches ~2) and the weights of most runs explode within a few
# hundred episodes. Shows riskrl's divergence handling: the run stops at the first weight with
# |w| > train.max_weight (or non-finite), is flagged `diverged` in train.csv and
# risk_summary.csv, and the CLI warns in one line; its (finite) weights are still evaluated.
name: continuous-poly-step1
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
        schedule: {type: constant, value: 1.0}, max_steps: 1000, log_every: 100,
        max_weight: 1.0e+6}
risk: {episodes: 100000, max_steps: 100, timeout: fail, mc_episodes: 100000, log_every: 100}
