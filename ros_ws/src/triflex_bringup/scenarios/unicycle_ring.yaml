# Four unicycles on a ring holding a 10 m square (the distance law, c = 1 m/s), each
# limited to 0.5 m/s and 1 rad/s: the agents scale their commands down before sending
# them (max_speed, max_turn_rate, keeping the curvature) and the simulator's physics
# enforces the same limits (robot_max_speed, robot_max_turn_rate); docs/robots.md.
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
    kinematics: unicycle
    lookahead: 0.2
    max_speed: 0.5
    max_turn_rate: 1.0
/**/simulator:
  ros__parameters:
    mode: lockstep
    dt: 0.01
    initial_positions: [3.5, 0.1, 13.8, -3.4, 10.9, 9.0, 2.4, 7.4]
    robot_models: [unicycle]
    robot_lookahead: [0.2]
    robot_max_speed: [0.5]
    robot_max_turn_rate: [1.0]
    heading_seed: 4
/**/monitor:
  ros__parameters:
    scenario: unicycle_ring
    expect_speed: 0.0
    headings: true
    max_time: 400.0
