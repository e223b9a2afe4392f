# The paper's continuous world with a free heading angle (env.actions: {type: continuous}) and
# the one-step Lagrangian actor-critic (algorithms/actor_critic.py): a Gaussian policy over the
# heading, its mean linear in the tile features, fixed std; a TD(0) critic on the same features.
# Risk: Monte Carlo of the greedy, mean-heading policy (theta = mu(s), no sampling) only.
# 3 seeds x 20,000 episodes: runs in seconds (`riskrl train` then `riskrl estimate-risk --method
# mc`; `riskrl report` does not draw this world's figures yet).
# Measured (seed 0): the learner finds the fail-fast local optimum of this world -- the start is
# 0.05 below the box's top edge with the obstacle below it, sampled headings rarely survive long
# enough to find the goal, and an immediate failure (-1 - eta) beats a later one -- so MC P_fail
# of the mean-heading policy is 0.9997-1.0 for 5 of the 6 runs (0.733 for eta 70, seed 2),
# against the compass SARSA's ~0.28 at eta 70. An open-box goal is learned (tests/test_actor_critic.py).
name: quick-continuous-ac
env:
  type: continuous
  box: [0.1, 0.1, 0.7, 0.7]
  obstacles: [[0.2, 0.2, 0.4, 0.6]]
  goals: [[0.2, 0.1, 0.3, 0.2]]
  start: [0.25, 0.65]
  step: [0.1, 0.1]
  noise_std: 0.0223606797749979
  collision: endpoint
  actions: {type: continuous}
features: {type: tile, low: [0.0, 0.0], high: [0.7, 0.7], width: [0.1, 0.1], tilings: 1}
rewards: {step_cost: 1.0, goal_reward: 5.0, eta: [15, 70]}
train: {algorithm: actor_critic, episodes: 20000, seeds: 3, seed: 0, gamma: 1.0,
        schedule: {type: constant, value: 0.1}, max_steps: 1000, log_every: 100,
        actor_critic: {std: 0.5, actor_ratio: 0.05}}
risk: {episodes: 0, max_steps: 100, timeout: fail, mc_episodes: 20000, log_every: 100}
