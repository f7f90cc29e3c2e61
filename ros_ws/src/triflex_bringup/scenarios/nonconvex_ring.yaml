# Six agents on a scale-free ring holding a non-convex arrow (docs/formations.md):
# every agent its corner's side ratio and angle, agents 1 and 2 the one distance
# d1 = |p1 - p2| = 20 m, which alone sets the size: ros2 param set /agent1 d1 30.0 and
# /agent2 d1 30.0 grow the arrow by half while it runs.  The scale gain's sign that
# holds a polygon depends on the polygon: here -0.3 1/s (slowest rate 0.205 1/s; +0.3 1/s
# would not hold it: scripts/check.sh says so and suggests the sign).
#
# A ROS 2 parameter file: copy it, edit it, and run
#   scripts/run.sh path/to/copy.yaml
/**:
  ros__parameters:
    agents: 6
    topology: ring
    law: scale_free
    vertices: [0.0, 0.0, 20.0, 0.0, 20.0, -5.0, 30.0, 5.0, 20.0, 15.0, 20.0, 10.0]
    d1: 20.0
    c: 5.0
    scale_gain: -0.3
/**/simulator:
  ros__parameters:
    mode: lockstep
    dt: 0.01
    initial_positions: [-2.0, 3.6, 17.5, -2.6, 18.8, -7.2, 31.4, 1.9, 23.2, 17.9, 16.0, 10.3]
    frame_mode: random
    frame_seed: 12
/**/monitor:
  ros__parameters:
    scenario: nonconvex_ring
    expect_speed: 0.0
    max_time: 300.0
