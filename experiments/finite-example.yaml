# A finite MDP given as arrays (env.type: finite): 8 states, 2 actions ("fast", "safe"), the
# rewards of every riskrl world (-1 a step, +10 at the goal, -eta at the cliff). From the start,
# "fast" takes the ledge (goal 0.85, cliff 0.15: 2 steps), "safe" the path; at the path's end
# "fast" risks 3% (4 steps), "safe" takes a detour (5 steps, no risk). Three optimal policies,
# switching at eta 6.67 and 23.3:
#   riskrl solve experiments/finite-example.yaml --delta 0.01 0.1
#   riskrl run experiments/finite-example.yaml
# For larger models put the same arrays in an .npz (numpy.savez) and write
# `env: {type: finite, model: my-model.npz}` (a path relative to this file).
name: finite-example
env:
  type: finite
  arrays:
    next_state:
    - - [1, 1]
      - [2, 2]
    - - [7, 6]
      - [7, 6]
    - - [3, 3]
      - [3, 3]
    - - [4, 4]
      - [4, 4]
    - - [7, 6]
      - [5, 5]
    - - [7, 7]
      - [7, 7]
    - - [6, 6]
      - [6, 6]
    - - [7, 7]
      - [7, 7]
    prob:
    - - [1.0, 0.0]
      - [1.0, 0.0]
    - - [0.85, 0.15]
      - [0.85, 0.15]
    - - [1.0, 0.0]
      - [1.0, 0.0]
    - - [1.0, 0.0]
      - [1.0, 0.0]
    - - [0.97, 0.03]
      - [1.0, 0.0]
    - - [1.0, 0.0]
      - [1.0, 0.0]
    - - [1.0, 0.0]
      - [1.0, 0.0]
    - - [1.0, 0.0]
      - [1.0, 0.0]
    kind: [0, 0, 0, 0, 0, 0, 1, 2]
    start: 0
    state_names: [start, ledge, path-1, path-2, path-end, detour, cliff, goal]
    action_names: [fast, safe]
rewards:
  step_cost: 1.0
  goal_reward: 10.0
  eta: [5.0, 15.0, 50.0]
train:
  algorithm: q_learning
  episodes: 20000
  seeds: 3
  schedule: {type: harmonic, every: 200}
risk: {episodes: 20000, mc_episodes: 20000, max_steps: 100}
