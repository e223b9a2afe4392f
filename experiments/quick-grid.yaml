# The paper grid at a size that runs in seconds: 3 seeds x 20,000 episodes.
name: quick-grid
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
rewards: {step_cost: 1.0, goal_reward: 5.0, eta: [15, 50]}
train:
  algorithm: q_learning
  episodes: 20000
  seeds: 3
  seed: 0
  schedule: {type: harmonic, every: 200}
  max_steps: 1000
  log_every: 100
risk: {episodes: 20000, max_steps: 100, timeout: fail, mc_episodes: 20000, log_every: 100}
