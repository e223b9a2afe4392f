# riskrl-bench-v1's free-angle world (issue 19 in the suite of issue 21): the paper's continuous
# world with a free heading angle learned by the actor-critic, exactly as
# experiments/quick-continuous-ac.yaml, but with the DP reference over 32 headings
# (env.actions.reference_headings) -- within ~0.01 of the 64-heading one in P_fail
# (docs/continuous-results.md) at a quarter of its cost (the suite's eta sweep: ~1 min).
name: continuous-free-angle
env:
  type: continuous
  box: [0.1, 0.1, 0.7, 0.7]
  obstacles: [[0.2, 0.2, 0.4, 0.6]]
  goals: [[0.2, 0.1, 0.3, 0.2]]
  start: [0.25, 0.65]
  step: [0.1, 0.1]
  noise_std: 0.0223606797749979
  collision: endpoint
  actions: {type: continuous, reference_headings: 32}   # the reference: the DP over 32 headings
features: {type: tile, low: [0.0, 0.0], high: [0.7, 0.7], width: [0.1, 0.1], tilings: 8}
rewards: {step_cost: 1.0, goal_reward: 5.0, eta: [15, 70]}
train: {algorithm: actor_critic, episodes: 100000, seeds: 3, seed: 0, gamma: 1.0,
        schedule: {type: constant, value: 0.1}, max_steps: 1000, log_every: 100,
        actor_critic: {std: 0.35, actor_ratio: 0.1, explore: 0.5, natural: true}}
risk: {episodes: 0, max_steps: 100, timeout: fail, mc_episodes: 20000, log_every: 100}
