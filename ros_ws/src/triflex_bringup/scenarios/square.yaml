# Four agents on a ring holding a 10 m square: each measures the agent before it
# and the one after it, holds both links' lengths and its corner's angle (the paper's
# angle bias, c = 1 m/s).  Stable: slowest rate 0.283 1/s.
#
# A ROS 2 parameter file: copy it, edit it, and run
#   scripts/run.sh path/to/copy.yaml
/**:
  ros__parameters:
    agents: 4
    topology: ring
    law: distance
    vertices: [0.0, 0.0, 10.0, 0.0, 10.0, 10.0, 0.0, 10.0]
    c: 1.0
/**/simulator:
  ros__parameters:
    mode: lockstep
    dt: 0.01
    initial_positions: [3.5, 0.1, 13.8, -3.4, 10.9, 9.0, 2.4, 7.4]
    frame_mode: random
    frame_seed: 4
/**/monitor:
  ros__parameters:
    scenario: square
    expect_speed: 0.0
    max_time: 200.0
