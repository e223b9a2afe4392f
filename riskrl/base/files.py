"""Every file name riskrl writes, in one place (the outputs are a contract: these names are part
of it). In ``base`` because the worlds name their tables too; the modules that write a file
import its name from here (``tests/test_layout.py`` checks that no other module spells one).

The figures of a run's report (``figures/*.png``, named per world in ``report/``) and the
names older versions wrote (``io.atomic._LEGACY``, a frozen record) are not listed here.
"""

# A run directory (``riskrl train`` / ``estimate-risk`` / ``run``; a sweep's run cells)
CONFIG = "config.yaml"
MANIFEST = "manifest.json"
TRAIN_CSV = "train.csv"  # one row per (group, seed, logged block)
RISK_CSV = "risk.csv"  # the TD(0) trace: one row per (group, seed, logged block)
RISK_SUMMARY_CSV = "risk_summary.csv"  # one row per (group, seed)
MULTIPLIER_CSV = "multiplier.csv"  # constrained runs: one row per (Delta, seed, update)
MULTIPLIER_SUMMARY_CSV = "multiplier_summary.csv"  # constrained runs: one row per (Delta, seed)
Q_NPZ = "q.npz"  # the learned Q tables of a world with a finite model
WEIGHTS_NPZ = "weights.npz"  # the learned weights of a continuous world
POLICY_CSV = "policy.csv"  # a finite model's greedy policies, one row per (group, seed, state)
SUMMARY_CSV = "summary.csv"  # `riskrl report`
SUMMARY_MD = "summary.md"

# `riskrl solve` / `frontier` (the exact or DP references)
OPTIMAL_CSV = "optimal.csv"
OPTIMAL_POLICY_CSV = "optimal_policy.csv"
BREAKPOINTS_CSV = "breakpoints.csv"
CONSTRAINED_CSV = "constrained.csv"
CONSTRAINED_POLICY_CSV = "constrained_policy.csv"
ROBUST_CSV = "robust_optimal.csv"
ROBUST_POLICY_CSV = "robust_policy.csv"
FRONTIER_CSV = "frontier.csv"
ETA_STEP_PNG = "eta_step.png"
EXACT_FRONTIER_PNG = "exact_frontier.png"
FRONTIER_PNG = "frontier.png"

# `riskrl tune-eta` and `riskrl certify` (both write a certificate.json)
TUNE_CSV = "tune.csv"
TUNE_PNG = "tune.png"
CERTIFICATE_JSON = "certificate.json"
EPISODES_CSV = "episodes.csv"

# `riskrl evaluate`, `riskrl benchmark`
EVALUATION_CSV = "evaluation.csv"
BENCHMARK_CSV = "benchmark.csv"
BENCHMARK_MD = "benchmark.md"
SUITE_YAML = "suite.yaml"  # a copy of the suite file
BENCHMARK_JSON = "benchmark.json"  # the results header: suite version, versions, machine, settings
BENCHMARK_TIMINGS_CSV = "benchmark_timings.csv"  # wall_seconds per benchmark.csv row (not reproducible)
BENCHMARK_TASK_JSON = "{key}.json"  # a cell's outcomes in tasks/ (--workers / --scheduler / --resume)
REGRET_VIOLATION_PNG = "regret_violation.png"
REGRET_STEPS_PNG = "regret_steps.png"
ANYTIME_CSV = "anytime.csv"  # a suite with ``anytime:``: one row per (world, Delta, method, seed, checkpoint)
ANYTIME_PNG = "anytime.png"  # median regret against budget over every world
ANYTIME_WORLD_PNG = "anytime_{world}.png"  # the same per world

# `riskrl sweep` (its cells are run, frontier or tune-eta directories)
SWEEP_YAML = "sweep.yaml"
SWEEP_CSV = "sweep.csv"
STATUS_CSV = "sweep_status.csv"
CELLS_CSV = "cells.csv"
SWEEP_PNG = "sweep.png"
TASK_NPZ = "{key}.npz"  # a seed block's results in tasks/ (``worlds.runs.RunResults``)

# A benchmark suite of record (``pipelines.suite``) and its leaderboard (``report.leaderboard``)
OPTIMA_CSV = "optima.csv"
SUITE_JSON = "suite.json"
SUITE_WORLDS_DIR = "worlds"  # the suite's generated experiments
LEADERBOARD_MD = "leaderboard.md"
PROFILES_PNG = "profiles.png"
