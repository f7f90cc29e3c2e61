# Fig. 4 of Garcia de Marina, Sun, Cao, Anderson (IFAC 2017): the triangle law
# (eq. 3flexW3) with d1 = 30 m, d2 = 10 m and a desired angle of 60 degrees
# from z1 = p1 - p2 to z2 = p2 - p3.  Expected end (Theorem 1): e1 = e2 = 0,
# inter-angle 60 deg, third side d3 = sqrt(d1^2 + d2^2 + 2 d1 d2 cos 60) m,
# all agents stopped; the triangle's orientation depends on the start.
# The paper gives no initial positions or gain: these are triflex's choice.
#
# A ROS 2 parameter file: copy it, edit it, and run
#   scripts/run.sh path/to/copy.yaml
/**:
  ros__parameters:
    d1: 30.0
    d2: 10.0
/**/simulator:
  ros__parameters:
    mode: lockstep
    dt: 0.01
    initial_positions: [-20.0, 10.0, 0.0, 0.0, 5.0, 12.0]
    frame_mode: random
    frame_seed: 1
/**/agent2:
  ros__parameters:
    law: triangle
    c: 1.0
    theta_deg: 60.0
/**/monitor:
  ros__parameters:
    scenario: fig4_triangle
    target_angle_deg: 60.0
    expect_e1: 0.0
    expect_e2: 0.0
    expect_angle_deg: 60.0
    expect_speed: 0.0
    max_time: 300.0
