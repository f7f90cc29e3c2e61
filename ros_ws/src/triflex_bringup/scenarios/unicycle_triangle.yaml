# Fig. 4's triangle (eq. 3flexW3, d1 = 30 m, d2 = 10 m, 60 degrees) driven by three
# unicycles (docs/robots.md): each robot controls the point l = 0.2 m ahead of its axle,
# its measurements are in its body frame (x along its heading) and it publishes
# v = u_x and omega = u_y / l.  The headings at t = 0 are drawn from heading_seed.
# c = 5 m/s makes the triangle's slow mode faster than the shipped fig4_triangle's.
#
# A ROS 2 parameter file: copy it, edit it, and run
#   scripts/run.sh path/to/copy.yaml
/**:
  ros__parameters:
    d1: 30.0
    d2: 10.0
    kinematics: unicycle
    lookahead: 0.2
/**/simulator:
  ros__parameters:
    mode: lockstep
    dt: 0.01
    initial_positions: [-20.0, 10.0, 0.0, 0.0, 5.0, 12.0]
    robot_models: [unicycle, unicycle, unicycle]
    robot_lookahead: [0.2, 0.2, 0.2]
    heading_seed: 7
/**/agent2:
  ros__parameters:
    law: triangle
    c: 5.0
    theta_deg: 60.0
/**/monitor:
  ros__parameters:
    scenario: unicycle_triangle
    target_angle_deg: 60.0
    expect_e1: 0.0
    expect_e2: 0.0
    expect_angle_deg: 60.0
    expect_speed: 0.0
    headings: true
    max_time: 300.0
