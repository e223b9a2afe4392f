# quick-continuous-ac.yaml with the actor-critic's std annealed (train.actor_critic.std_final):
# sigma starts at 0.5 rad and shrinks geometrically to 0.2 over 300,000 episodes, 10 seeds. Wide
# early exploration, a precise policy late: the mean-heading policy's MC P_fail at eta 15 is
# 0.173 (median of 10 seeds) against the fixed std's 0.241 and the free angle's DP optimum 0.146
# (docs/continuous-results.md, "An annealed std"). Runs in ~7 s (`riskrl run`).
name: quick-continuous-ac-anneal
env:
  type: continuous
  box: [0.1, 0.1, 0.7, 0.7]
  obstacles: [[0.2, 0.2, 0.4, 0.6]]
  goals: [[0.2, 0.1, 0.3, 0.2]]
  start: [0.25, 0.65]
  step: [0.1, 0.1]
  noise_std: 0.0223606797749979
  collision: endpoint
  actions: {type: continuous}
features: {type: tile, low: [0.0, 0.0], high: [0.7, 0.7], width: [0.1, 0.1], tilings: 8}
rewards: {step_cost: 1.0, goal_reward: 5.0, eta: [15, 70]}
train: {algorithm: actor_critic, episodes: 300000, seeds: 10, seed: 0, gamma: 1.0,
        schedule: {type: constant, value: 0.1}, max_steps: 1000, log_every: 100,
        actor_critic: {std: 0.5, std_final: 0.2, actor_ratio: 0.1, explore: 0.5, natural: true}}
risk: {episodes: 0, max_steps: 100, timeout: fail, mc_episodes: 20000, log_every: 100}
