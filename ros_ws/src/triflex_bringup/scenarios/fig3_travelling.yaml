# Fig. 3 of Garcia de Marina, Sun, Cao, Anderson (IFAC 2017): the biased law
# (eq. 3flexmu) with mu2 = -mu1 = 1 m/s (eq. muc with c = -1 < 0), d1 = 30 m,
# d2 = 10 m.  Expected end (Proposition 1, set U_u): collinear with agents 1
# and 3 on the same side of agent 2 (inter-angle 180 deg), e1 = e2 = -2c/3 =
# 2/3 m whatever d1 and d2, and the formation travels at 2|c|/3 = 2/3 m/s
# with agent 2 leading (docs/paper.md, errata: not 3|c|/2).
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
    frame_seed: 3
/**/agent2:
  ros__parameters:
    law: biased
    mu1: -1.0
    mu2: 1.0
/**/monitor:
  ros__parameters:
    scenario: fig3_travelling
    target_angle_deg: 180.0
    expect_e1: 0.6666666666666666
    expect_e2: 0.6666666666666666
    expect_angle_deg: 180.0
    expect_speed: 0.6666666666666666
    max_time: 400.0
