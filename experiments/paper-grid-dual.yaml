# The paper's grid (Section II) with the chance constraint met online instead of a hand-set eta:
# eta is learned beside the policy by dual ascent, one update per 1,000 episodes, against each
# Delta. The exact optimum: Delta = 0.35 and 0.40 have eta* = 26.51 (one breakpoint, mixed
# between its two routes), 0.50 has eta* = 3.30 (`riskrl solve experiments/paper-grid.yaml
# --delta 0.4`). PID Lagrangian: `--set constraint.method=pid`.
name: paper-grid-dual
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
rewards: {step_cost: 1.0, goal_reward: 5.0}   # no eta: it is learned (constraint below)
constraint:
  delta: [0.35, 0.40, 0.50]
  method: dual          # dual | pid
  update_every: 1000    # episodes per update (a multiple of train.log_every)
  eta_init: 0.0
  eta_max: 1000.0
  lr: 5.0               # dual ascent step
  kp: 20.0              # PID gains (method: pid)
  ki: 2.0
  kd: 0.0
  ema: 0.95
  d_delay: 10
  snapshots: 20         # greedy policies kept from the last updates (their mixture is reported)
train:
  algorithm: q_learning
  episodes: 100000
  seeds: 10
  seed: 0
  gamma: 1.0
  schedule: {type: harmonic, every: 1000}
  max_steps: 1000
  log_every: 100
risk: {episodes: 100000, max_steps: 100, timeout: fail, mc_episodes: 100000, log_every: 100}
