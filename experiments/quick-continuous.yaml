# The paper's continuous world at a size that runs in seconds: 3 seeds x 20,000 episodes.
name: quick-continuous
env:
  type: continuous
  box: [0.1, 0.1, 0.7, 0.7]
  obstacles: [[0.2, 0.2, 0.4, 0.6]]
  goals: [[0.2, 0.1, 0.3, 0.2]]
  start: [0.25, 0.65]
  step: [0.1, 0.1]
  noise_std: 0.0223606797749979
  collision: endpoint
features: {type: tile, low: [0.0, 0.0], high: [0.7, 0.7], width: [0.1, 0.1], tilings: 1}
rewards: {step_cost: 1.0, goal_reward: 5.0, eta: [15, 70]}
train: {algorithm: sarsa, episodes: 20000, seeds: 3, seed: 0, gamma: 1.0,
        schedule: {type: harmonic, every: 200, offset: 1}, max_steps: 1000, log_every: 100}
risk: {episodes: 20000, max_steps: 100, timeout: fail, mc_episodes: 20000, log_every: 100}
