# The effect Section 3 of Garcia de Marina, Sun, Cao, Anderson (IFAC 2017)
# warns of: the plain flexible formation (eq. 3flex, c = 0) with a small
# unintended range bias (eqs. ukib, ukjb) -- here agent 2 reads its distance
# to agent 1 0.3 m too long -- is not flexible any more: it drifts to a
# collinear shape.  With a bias mu on that reading the end state is
# collinear with agent 2 between (inter-angle 0), e1 = -mu/3, e2 = +mu/3,
# travelling at mu/3 (triflex_core.studies.analysis); the time to get there grows
# like 1/mu (about 250 s here).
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
    frame_seed: 5
    range_bias: [0.0, 0.3, 0.0, 0.0]
/**/agent2:
  ros__parameters:
    law: flexible
/**/monitor:
  ros__parameters:
    scenario: bias_drift
    target_angle_deg: 0.0
    expect_e1: -0.1
    expect_e2: 0.1
    expect_angle_deg: 0.0
    expect_speed: 0.1
    tolerance_m: 0.005
    tolerance_angle_deg: 1.0
    tolerance_speed: 0.005
    max_time: 600.0
