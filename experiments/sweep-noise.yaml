# The paper grid under four slip levels, both etas, 10 seeds in tasks of 5 seeds:
#   riskrl sweep experiments/sweep-noise.yaml --workers 2     (under a minute on 2 cores)
#   riskrl report results/sweep-noise
name: sweep-noise
experiment: paper-grid.yaml          # relative to this file
command: run                         # run | frontier | tune-eta
grid:                                # Cartesian product: any --set key with a list of values
  env.success_prob: [0.8, 0.85, 0.9, 0.95]
# zip:                               # groups whose lists advance together, e.g.
#   - {train.episodes: [20000, 100000], train.log_every: [100, 1000]}
set: [risk.episodes=50000, risk.mc_episodes=50000]   # fixed overrides of every cell
seeds_per_task: 5
