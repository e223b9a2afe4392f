# Section II of the paper: the 8x8 grid world, 10 seeds x 100,000 episodes, eta = 15 and 50.
name: paper-grid
env:
  type: grid
  layout: |
    ########
    #.S....#
    #.##...#
    #.##...#
    #.##...#
    #.##...#
    #.G....#
    ########
  success_prob: 0.9
rewards: {step_cost: 1.0, goal_reward: 5.0, eta: [15, 50]}   # eta: number or list
train:
  algorithm: q_learning
  episodes: 100000
  seeds: 10
  seed: 0                                  # master seed
  gamma: 1.0
  schedule: {type: harmonic, every: 1000}  # epsilon = alpha = 1/k in block k
  max_steps: 1000
  log_every: 100
risk: {episodes: 100000, max_steps: 100, timeout: fail, mc_episodes: 100000, log_every: 100}
