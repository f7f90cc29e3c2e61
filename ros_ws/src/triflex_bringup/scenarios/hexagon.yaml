# Six agents on a ring holding a regular hexagon of side 10 m (c = 1 m/s).
# Stable: slowest rate 0.203 1/s.
#
# A ROS 2 parameter file: copy it, edit it, and run
#   scripts/run.sh path/to/copy.yaml
/**:
  ros__parameters:
    agents: 6
    topology: ring
    law: distance
    vertices: [10.0, 0.0, 5.0, 8.6603, -5.0, 8.6603, -10.0, 0.0, -5.0, -8.6603, 5.0, -8.6603]
    c: 1.0
/**/simulator:
  ros__parameters:
    mode: lockstep
    dt: 0.01
    initial_positions: [9.0, 2.2, 6.4, 10.3, -5.5, 12.6, -6.0, 3.6, -7.5, -7.2, 6.3, -7.8]
    frame_mode: random
    frame_seed: 6
/**/monitor:
  ros__parameters:
    scenario: hexagon
    expect_speed: 0.0
    max_time: 200.0
