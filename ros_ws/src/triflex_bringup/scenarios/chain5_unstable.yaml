# Five agents on a chain curling inwards: every link and every inner angle
# held, and still the desired shape is NOT locally exponentially stable (eigenvalue
# +0.0052 1/s at c = 1 m/s, and the same sign for c = 0.3, 3 or 10 m/s).  scripts/run.sh
# and scripts/check.sh refuse it and suggest closing the chain into a ring (topology: ring,
# slowest rate 0.198 1/s); scripts/run.sh chain5_unstable --allow-unstable runs it anyway
# and the formation drifts away from the shape (docs/formations.md).
/**:
  ros__parameters:
    agents: 5
    topology: chain
    law: distance
    vertices: [0.0, 0.0, 10.0, 0.0, 21.0, -1.0, 18.0, -14.0, 7.0, -7.0]
    c: 1.0
/**/simulator:
  ros__parameters:
    mode: lockstep
    dt: 0.01
    initial_positions: [0.1, -0.3, 9.7, -0.3, 22.0, -0.7, 18.3, -14.3, 7.4, -7.8]
    frame_mode: random
    frame_seed: 6
/**/monitor:
  ros__parameters:
    scenario: chain5_unstable
    expect_speed: 0.0
    max_time: 300.0
