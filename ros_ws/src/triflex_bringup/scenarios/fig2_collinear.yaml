# Fig. 2 of Garcia de Marina, Sun, Cao, Anderson (IFAC 2017): the biased law
# (eq. 3flexmu) with mu1 = -mu2 = 1 m/s (eq. muc, c = 1 > 0), d1 = 30 m,
# d2 = 10 m.  Expected end (Proposition 1, set U_d): collinear with agent 2
# between the others (inter-angle 0), e1 = e2 = 0, all agents stopped.
# The paper gives no initial positions: these are triflex's choice.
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
    frame_seed: 2
/**/agent2:
  ros__parameters:
    law: biased
    mu1: 1.0
    mu2: -1.0
/**/monitor:
  ros__parameters:
    scenario: fig2_collinear
    target_angle_deg: 0.0
    expect_e1: 0.0
    expect_e2: 0.0
    expect_angle_deg: 0.0
    expect_speed: 0.0
    max_time: 300.0
