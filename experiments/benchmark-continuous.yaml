# Delta-targeting methods in the paper's continuous world against the DP reference:
#   riskrl benchmark experiments/benchmark-continuous.yaml      (a few minutes on 2 cores)
# Policies are judged by Monte Carlo in the true dynamics (mc_episodes rollouts, 95% Wilson
# interval); J*(Delta) is the best mixture of the DP reference's policies (DP-model values), an
# approximation: a learned policy can beat it, and a negative regret says by how much.
name: benchmark-continuous
seeds: 5
budget: 100000
mc_episodes: 20000
methods: [fixed-eta, tune-eta, tune-eta-mixture, dual, pid]
fixed_eta: {etas: [0, 2, 5, 10, 20, 35, 50, 100]}
tune: {trials: 10, confidence: 0.95, eta_max: 200}   # eta_max is also the top of the DP sweep
worlds:
  - {name: paper-1-tiling, experiment: paper-continuous.yaml, deltas: [0.40, 0.50, 0.60]}
  - {name: tiles-8, experiment: continuous-tiles8.yaml, deltas: [0.40, 0.50, 0.60]}
