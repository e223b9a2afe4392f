# The benchmark of record: every method on every (world, Delta) cell of the suite riskrl-bench-v1
# (its 13 worlds, 39 Deltas and stored optima; the suite's version is checked first):
#   riskrl benchmark experiments/benchmark-v1.yaml --workers 2
# 13 worlds x 10 seeds = 130 cells (tasks); the estimate is in docs/benchmark-suites.md.
name: benchmark-v1
suite: suites/riskrl-bench-v1
seeds: 10                      # independent replicas (master seeds 0..9)
budget: 100000                 # training episodes per method and seed
mc_episodes: 20000             # Monte Carlo rollouts per policy (fixed-eta's choice; continuous judging)
anytime: {checkpoints: 5, first: 0.01}  # budgets 1,000 .. 100,000: each method re-run at each (docs/benchmark-suites.md)
methods: [fixed-eta, tune-eta, tune-eta-mixture, dual, pid]
fixed_eta: {etas: [0, 2, 5, 10, 20, 35, 50, 100]}
tune: {trials: 10, confidence: 0.95, eta_max: 1000}
dual: {update_every: 1000, lr: 5, eta_max: 1000, snapshots: 20}
pid: {update_every: 1000, kp: 20, ki: 2, kd: 0, ema: 0.95, d_delay: 10, snapshots: 20}
