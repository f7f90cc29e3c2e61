# The plain flexible formation (eq. 3flex): only the two distances are
# controlled.  Expected end: e1 = e2 = 0 with an inter-angle that depends on
# the start (set Z, eq. noshape), all agents stopped.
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
    frame_seed: 4
/**/agent2:
  ros__parameters:
    law: flexible
/**/monitor:
  ros__parameters:
    scenario: flexible
    expect_e1: 0.0
    expect_e2: 0.0
    expect_speed: 0.0
    max_time: 120.0
