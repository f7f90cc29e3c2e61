# Ten agents on a ring holding a regular decagon (circumradius 15 m, side 9.27 m),
# c = 3 m/s.  Stable: slowest rate 0.255 1/s (with c = 1 m/s it is 0.091 1/s).
#
# A ROS 2 parameter file: copy it, edit it, and run
#   scripts/run.sh path/to/copy.yaml
/**:
  ros__parameters:
    agents: 10
    topology: ring
    law: distance
    vertices: [15.0, 0.0, 12.1353, 8.8168, 4.6353, 14.2658, -4.6353, 14.2658, -12.1353, 8.8168, -15.0, 0.0, -12.1353, -8.8168, -4.6353, -14.2658, 4.6353, -14.2658, 12.1353, -8.8168]
    c: 3.0
/**/simulator:
  ros__parameters:
    mode: lockstep
    dt: 0.01
    initial_positions: [18.6, -2.3, 14.8, 6.0, 4.7, 11.4, -3.1, 17.0, -12.7, 12.5, -12.4, -1.3, -11.5, -6.8, -2.0, -10.8, 1.8, -12.3, 9.3, -5.6]
    frame_mode: random
    frame_seed: 10
/**/monitor:
  ros__parameters:
    scenario: ring10
    expect_speed: 0.0
    max_time: 200.0
