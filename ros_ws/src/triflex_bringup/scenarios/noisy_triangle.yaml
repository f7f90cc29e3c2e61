# The triangle of Fig. 4 (eq. 3flexW3, d1 = 30 m, d2 = 10 m, 60 deg) with
# seeded Gaussian sensor noise: 0.1 m on every range and 1 deg on every
# bearing.  The errors settle in a band around the noise-free equilibrium
# instead of at it; the monitor's bands are widened to match.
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
    range_noise_std: 0.1
    bearing_noise_std_deg: 1.0
    noise_seed: 7
/**/agent2:
  ros__parameters:
    law: triangle
    c: 1.0
    theta_deg: 60.0
/**/monitor:
  ros__parameters:
    scenario: noisy_triangle
    target_angle_deg: 60.0
    expect_e1: 0.0
    expect_e2: 0.0
    expect_angle_deg: 60.0
    tolerance_m: 0.05
    tolerance_angle_deg: 1.0
    tolerance_speed: 1.0
    max_time: 300.0
