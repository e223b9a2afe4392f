# Delta-targeting methods with a free heading angle (env.actions: {type: continuous}, learned by
# the actor-critic of algorithms/actor_critic.py) in the paper's continuous world, against the
# DP reference over 64 headings (env.actions.reference_headings; its P_fail is within ~0.01 of
# the continuous-action optimum, docs/continuous-results.md):
#   riskrl benchmark experiments/benchmark-continuous-actions.yaml
# Policies (the mean heading, train.actor_critic.risk_policy: mean) are judged by Monte Carlo in
# the true dynamics (mc_episodes rollouts, 95% Wilson interval); J*(Delta) is the best mixture
# of the DP reference's policies (DP-model values), an approximation: a learned policy can beat
# it, and a negative regret says by how much. The actor-critic needs ~100,000 episodes per eta
# to leave the fail-at-once policy (docs/continuous-results.md), hence a budget of 400,000:
# 100,000 per fixed eta, 40,000 per tune trial. The DP sweep over 64 headings is the slow part
# (minutes; see the README's issue-19 section).
name: benchmark-continuous-actions
seeds: 5
budget: 400000
mc_episodes: 20000
methods: [fixed-eta, tune-eta, tune-eta-mixture, dual, pid]
fixed_eta: {etas: [5, 15, 35, 70]}
tune: {trials: 10, confidence: 0.95, eta_max: 200}   # eta_max is also the top of the DP sweep
worlds:
  - {name: free-angle-tiles-8, experiment: quick-continuous-ac.yaml, deltas: [0.25, 0.35, 0.50]}
  # the same world with the std annealed from 0.5 to 0.2 (quick-continuous-ac-anneal.yaml's options)
  - {name: free-angle-anneal, experiment: quick-continuous-ac.yaml, deltas: [0.25, 0.35, 0.50],
     set: ["train.actor_critic.std=0.5", "train.actor_critic.std_final=0.2"]}
