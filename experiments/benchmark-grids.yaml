# Delta-targeting methods on five grid worlds against the exact constrained optimum:
#   riskrl benchmark experiments/benchmark-grids.yaml        (a few minutes on 2 cores)
name: benchmark-grids
seeds: 10                      # independent replicas (master seed = seed index)
budget: 100000                 # training episodes per method and seed
mc_episodes: 20000             # Monte Carlo rollouts per policy for fixed-eta's choice
methods: [fixed-eta, tune-eta, tune-eta-mixture, dual, pid]
fixed_eta: {etas: [0, 2, 5, 10, 20, 35, 50, 100]}
tune: {trials: 10, confidence: 0.95, eta_max: 1000}
dual: {update_every: 1000, lr: 5, eta_max: 1000, snapshots: 20}          # algorithms.multipliers defaults
pid: {update_every: 1000, kp: 20, ki: 2, kd: 0, ema: 0.95, d_delay: 10, snapshots: 20}
worlds:
  - {name: paper, experiment: paper-grid.yaml, deltas: [0.34, 0.40, 0.46]}
  - {name: corridor, experiment: grids/corridor.yaml, deltas: [0.35, 0.40, 0.50]}
  - {name: room, experiment: grids/room.yaml, deltas: [0.10, 0.20, 0.30]}
  - {name: maze, experiment: grids/maze.yaml, deltas: [0.20, 0.30, 0.40]}
  - {name: two-goals, experiment: grids/two-goals.yaml, deltas: [0.05, 0.10, 0.15]}
