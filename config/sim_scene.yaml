# Scene of the simulated robot (scripts/run_sim, sim.launch.py). The plant reads `world:` (the
# bodies on its floor and where the snake starts; format: docs/sim.md); the mock link boards
# read the rest (sensor noise, board faults; format: docs/sensors.md, "Mock boards"). With the
# plant, the boards' load cells and IR rangers report its physics: the weight on the floor, the
# walls the rays see and any body the shell pushes against.
scene:
  noise_counts: 2.0
  seed: 1
  world:
    start: {x_m: 0.0, y_m: 0.0, yaw_deg: 0.0}    # tail link at the origin, the body along +x
    bodies:
      # a wall on the snake's left, 0.6 m tall: the upward-looking IR rangers see it
      - {name: wall, shape: box, size_m: [2.0, 0.1, 0.6], position_m: [0.3, 0.75, 0.3]}
      # a crate behind the tail, on the way of the sidewinding body
      - {name: crate, shape: box, size_m: [0.3, 0.3, 0.3], position_m: [-0.45, 0.3, 0.15]}
