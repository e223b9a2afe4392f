# A tiny racetrack (experiments/tracks/tiny.txt, 552 states at max_speed 2): runs in seconds.
# State: position and velocity; 9 accelerations, ignored with probability slip; a crash
# (a wall or off the map on any sub-step of the move) is the failure (riskrl.envs.racetrack).
name: racetrack-tiny
env:
  type: racetrack
  max_speed: 2
  slip: 0.1
  track: |
    ###....F
    ##.....F
    ##..####
    ##..####
    #...####
    #...####
    #SS.####
    ########
rewards: {step_cost: 1.0, goal_reward: 20.0, eta: [0, 10, 50]}
train:
  algorithm: q_learning
  episodes: 20000
  seeds: 3
  seed: 0
  schedule: {type: harmonic, every: 2000}
  max_steps: 1000
  log_every: 1000
risk: {episodes: 20000, max_steps: 200, timeout: fail, mc_episodes: 100000, log_every: 1000}
