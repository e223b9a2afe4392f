# riskrl-bench-v1: the benchmark suite of record (issue 21). Build its directory, with every
# optimum, by `riskrl suite build experiments/suites/riskrl-bench-v1.yaml --force`;
# `... check experiments/suites/riskrl-bench-v1` re-solves every optimum and re-derives the version.
name: riskrl-bench-v1
template: ../grids/room.yaml           # train / risk sections of the generated maps
rewards: {step_cost: 1.0, eta: [15, 50]}   # goal_reward: 4 (rows + cols) per generated map
delta_fractions: [0.2, 0.5, 0.8]      # of [P_fail at eta_max, max P_fail of a goal-reaching optimum]
eta_max: 1000
generated:
  - {prefix: gen16, rows: 16, cols: 16, density: 0.20, success_prob: 0.85, seeds: [0, 1]}
  - {prefix: gen32, rows: 32, cols: 32, density: 0.20, success_prob: 0.90, seeds: [0, 1]}
  - {prefix: gen64, rows: 64, cols: 64, density: 0.15, success_prob: 0.90, seeds: [0, 1]}
experiments:                           # paper: its benchmark Deltas; the others by delta_fractions
  - {name: paper, experiment: ../paper-grid.yaml, deltas: [0.34, 0.40, 0.46]}
  - {name: corridor, experiment: ../grids/corridor.yaml}
  - {name: room, experiment: ../grids/room.yaml}
  - {name: maze, experiment: ../grids/maze.yaml}
  - {name: two-goals, experiment: ../grids/two-goals.yaml}
  - {name: racetrack, experiment: ../racetrack.yaml}       # Sutton & Barto's first track, 23,654 states
  - {name: continuous, experiment: ../paper-continuous.yaml, eta_max: 200}   # the DP reference's sweep
  - {name: free-angle, experiment: ../continuous-free-angle.yaml, eta_max: 200}   # actor-critic; DP over 32 headings
