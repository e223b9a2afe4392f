# The paper's continuous world with a free heading angle (env.actions: {type: continuous, speed: true}) and
# the one-step Lagrangian actor-critic (algorithms/actor_critic.py): a Gaussian policy over the
# heading, its mean linear in the tile features, fixed std; a TD(0) critic on the same features;
# the natural gradient of the mean (the plain one times std^2) and half the episodes from
# exploring starts (a uniform safe point of the box). 8 offset tilings (as
# experiments/continuous-tiles8.yaml): with the paper's one tiling the heading field is too coarse.
# Risk: Monte Carlo of the greedy, mean-heading policy (theta = mu(s), no sampling).
#
# This file: experiments/quick-continuous-ac.yaml with a speed factor (issue 19): the action is
# (theta, v), v in [0, 1] scaling the step (env.actions: {type: continuous, speed: true}); the
# actor-critic's second Gaussian head over u, v = logistic(u); its DP reference over 64 headings
# x 4 speeds (reference_speeds). 10 seeds x 100,000 episodes (`riskrl train` then `riskrl
# estimate-risk --method mc`). Measured results: docs/continuous-results.md ("A speed factor").
name: quick-continuous-ac-speed
env:
  type: continuous
  box: [0.1, 0.1, 0.7, 0.7]
  obstacles: [[0.2, 0.2, 0.4, 0.6]]
  goals: [[0.2, 0.1, 0.3, 0.2]]
  start: [0.25, 0.65]
  step: [0.1, 0.1]
  noise_std: 0.0223606797749979
  collision: endpoint
  actions: {type: continuous, speed: true}
features: {type: tile, low: [0.0, 0.0], high: [0.7, 0.7], width: [0.1, 0.1], tilings: 8}
rewards: {step_cost: 1.0, goal_reward: 5.0, eta: [15, 70]}
train: {algorithm: actor_critic, episodes: 100000, seeds: 10, seed: 0, gamma: 1.0,
        schedule: {type: constant, value: 0.1}, max_steps: 1000, log_every: 100,
        actor_critic: {std: 0.35, actor_ratio: 0.1, explore: 0.5, natural: true}}
risk: {episodes: 0, max_steps: 100, timeout: fail, mc_episodes: 20000, log_every: 100}
