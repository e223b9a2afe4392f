# The paper's continuous world with a better feature map, chosen by measurement: 8 offset
# tilings (Sutton & Barto 9.5.4, displacement (1, 3)) of 0.1-wide tiles, alpha / 8 per tiling.
# 10 seeds x 100,000 episodes: eta = 70 -> all 10 seeds E, median MC P_fail 0.287 (a near-optimal
# DP reference is ~0.29; the paper's one tiling gives ~0.48). See docs/continuous-results.md.
name: continuous-tiles8
env:
  type: continuous
  box: [0.1, 0.1, 0.7, 0.7]            # x_min, y_min, x_max, y_max (open)
  obstacles: [[0.2, 0.2, 0.4, 0.6]]    # closed rectangles
  goals: [[0.2, 0.1, 0.3, 0.2]]
  start: [0.25, 0.65]
  step: [0.1, 0.1]                     # beta1, beta2
  noise_std: 0.0223606797749979        # sqrt(0.0005)
  collision: endpoint
features: {type: tile, low: [0.0, 0.0], high: [0.7, 0.7], width: [0.1, 0.1], tilings: 8}
rewards: {step_cost: 1.0, goal_reward: 5.0, eta: [15, 70]}
train: {algorithm: sarsa, episodes: 100000, seeds: 10, seed: 0, gamma: 1.0,
        schedule: {type: harmonic, every: 1000, offset: 1}, max_steps: 1000, log_every: 100}
risk: {episodes: 100000, max_steps: 100, timeout: fail, mc_episodes: 100000, log_every: 100}
