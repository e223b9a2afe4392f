name: gen16-s1
env:
  type: grid
  layout: '################

    #S..........#..#

    #...#..#.......#

    #...#.##.....#.#

    #.....#....#...#

    #....#.#...#.#.#

    #..........#...#

    #..#..........##

    #...........#..#

    #....#....#.#..#

    #..............#

    #.......#......#

    #.#...#........#

    #.#.....##..#..#

    #..####.......G#

    ################

    '
  success_prob: 0.85
rewards:
  step_cost: 1.0
  eta:
  - 15
  - 50
  goal_reward: 128.0
train:
  algorithm: q_learning
  episodes: 100000
  seeds: 10
  seed: 0
  schedule:
    type: harmonic
    every: 1000
    offset: 0
  max_steps: 1000
  log_every: 1000
risk:
  episodes: 0
  max_steps: 200
  timeout: fail
  mc_episodes: 20000
  log_every: 100
