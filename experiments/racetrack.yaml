# The first racetrack of Sutton & Barto's exercise 5.12 (re-drawn: experiments/tracks/), 23,654 states.
# State: position and velocity; 9 accelerations, ignored with probability slip; a crash
# (a wall or off the map on any sub-step of the move) is the failure (riskrl.envs.racetrack).
name: racetrack
env:
  type: racetrack
  max_speed: 4
  slip: 0.1
  track: |
    ###.............F
    ##..............F
    ##..............F
    #...............F
    ................F
    ................F
    ..........#######
    .........########
    .........########
    .........########
    .........########
    .........########
    .........########
    .........########
    #........########
    #........########
    #........########
    #........########
    #........########
    #........########
    #........########
    #........########
    ##.......########
    ##.......########
    ##.......########
    ##.......########
    ##.......########
    ##.......########
    ##.......########
    ###......########
    ###......########
    ###SSSSSS########
rewards: {step_cost: 1.0, goal_reward: 20.0, eta: [0, 10, 30, 100]}
train:
  algorithm: q_learning
  episodes: 200000
  seeds: 4
  seed: 0
  schedule: {type: harmonic, every: 2000}
  max_steps: 1000
  log_every: 1000
risk: {episodes: 200000, max_steps: 200, timeout: fail, mc_episodes: 100000, log_every: 1000}
