# Scene of the simulated robot's mock link boards (scripts/run_sim, sim.launch.py): something to
# see on every sensor topic. Format: docs/sensors.md, "Mock boards".
scene:
  noise_counts: 2.0
  seed: 1
  contacts:   # the body's weight on the ground under link 3, and a push on the head's side
    - {link: link3, force_n: [0.0, 0.0, 8.0], x_m: 0.0, start_s: 0.0, end_s: .inf}
    - {link: link5, force_n: [0.0, -5.0, 0.0], x_m: 0.05, start_s: 4.0, end_s: 7.0}
  obstacles:  # an obstacle approaching the head's first IR ranger
    - {link: link5, sensor: ir1, start_m: 0.6, end_m: 0.12, start_s: 2.0, duration_s: 6.0}
