# Five agents on a chain (docs/formations.md): links z_k = p_k - p_{k+1} of the
# zig-zag through these vertices, each inner agent holding its angle with the paper's
# angle bias (eq. 3flexW3) at c = 3 m/s.  The stability check passes it: slowest rate
# 0.079 1/s (time constant 12.6 s).  Not every chain is so lucky: chain5_unstable.
#
# A ROS 2 parameter file: copy it, edit it, and run
#   scripts/run.sh path/to/copy.yaml
/**:
  ros__parameters:
    agents: 5
    topology: chain
    law: distance
    vertices: [0.0, 0.0, 10.0, 0.0, 16.0, 8.0, 26.0, 8.0, 32.0, 0.0]
    c: 3.0
/**/simulator:
  ros__parameters:
    mode: lockstep
    dt: 0.01
    initial_positions: [2.4, 2.5, 10.1, -1.7, 12.4, 7.1, 25.3, 4.4, 28.4, 4.0]
    frame_mode: random
    frame_seed: 5
/**/monitor:
  ros__parameters:
    scenario: chain5
    expect_speed: 0.0
    max_time: 400.0
