# Link boards of the FUM-Snake 5 (paper Sect. 5, Fig. 8): each link module carries one control board
# reading eight load cells and eight IR distance sensors, polled over RS-485
# (docs/link_board_protocol.md). Read by fumsnake_sensors (link_sensors_node, mock_link_boards)
# through fumsnake_sensors.calibration.load_link_sensors_config, checked against the robot config:
# one board per robot link (link1 = tail .. link<n>).
# Frame: link<i> (REP-103: x along the link towards the head, z up when flat, origin at the link
# centre); positions in m, directions are unit vectors (normalised on load).
link_sensors:
  # Load cells: two rings of four at x = -/+0.05 m on the 0.07 m shell (left, top, right, bottom).
  # `direction` is the force on the link that a positive reading means (a push inwards).
  cells:
    - {name: cell1, position_m: [-0.05, 0.07, 0.0], direction: [0.0, -1.0, 0.0]}
    - {name: cell2, position_m: [-0.05, 0.0, 0.07], direction: [0.0, 0.0, -1.0]}
    - {name: cell3, position_m: [-0.05, -0.07, 0.0], direction: [0.0, 1.0, 0.0]}
    - {name: cell4, position_m: [-0.05, 0.0, -0.07], direction: [0.0, 0.0, 1.0]}
    - {name: cell5, position_m: [0.05, 0.07, 0.0], direction: [0.0, -1.0, 0.0]}
    - {name: cell6, position_m: [0.05, 0.0, 0.07], direction: [0.0, 0.0, -1.0]}
    - {name: cell7, position_m: [0.05, -0.07, 0.0], direction: [0.0, 1.0, 0.0]}
    - {name: cell8, position_m: [0.05, 0.0, -0.07], direction: [0.0, 0.0, 1.0]}
  # IR rangers: two rings of four at x = -/+0.075 m looking outwards (the beam is the frame's x
  # axis of link<i>_ir<k>, as sensor_msgs/Range expects).
  ir_sensors:
    - {name: ir1, position_m: [-0.075, 0.07, 0.0], direction: [0.0, 1.0, 0.0]}
    - {name: ir2, position_m: [-0.075, 0.0, 0.07], direction: [0.0, 0.0, 1.0]}
    - {name: ir3, position_m: [-0.075, -0.07, 0.0], direction: [0.0, -1.0, 0.0]}
    - {name: ir4, position_m: [-0.075, 0.0, -0.07], direction: [0.0, 0.0, -1.0]}
    - {name: ir5, position_m: [0.075, 0.07, 0.0], direction: [0.0, 1.0, 0.0]}
    - {name: ir6, position_m: [0.075, 0.0, 0.07], direction: [0.0, 0.0, 1.0]}
    - {name: ir7, position_m: [0.075, -0.07, 0.0], direction: [0.0, -1.0, 0.0]}
    - {name: ir8, position_m: [0.075, 0.0, -0.07], direction: [0.0, 0.0, -1.0]}
  # Sharp GP2Y0A21YK0F-class ranger on a 12-bit ADC at 3.3 V: output voltage vs distance from the
  # data sheet, counts = V / 3.3 V * 4095. Piecewise linear between the points.
  ir_curve:
    raw_counts: [496, 620, 745, 931, 1117, 1613, 2854]
    range_m: [0.80, 0.60, 0.50, 0.40, 0.30, 0.20, 0.10]
  ir_min_range_m: 0.10
  ir_max_range_m: 0.80
  ir_field_of_view_deg: 6.0
  # force_N = gain_n_per_count * (raw - offset_counts); used for links not listed under `boards`.
  default_calibration: {gain_n_per_count: 0.01, offset_counts: 0}
  # Per link: bus address (default: the link index) and the calibration of its eight cells
  # (bench calibration with reference weights; gains in N per ADC count, offsets in counts).
  boards:
    link1:
      address: 1
      gain_n_per_count: [0.0101, 0.01019, 0.01024, 0.01035, 0.01019, 0.01034, 0.00962, 0.00997]
      offset_counts: [-9, -34, -20, -26, 7, 20, -9, 8]
    link2:
      address: 2
      gain_n_per_count: [0.01004, 0.01006, 0.00961, 0.00977, 0.00982, 0.01033, 0.01021, 0.00973]
      offset_counts: [-31, -23, 39, 39, 16, -24, -24, -40]
    link3:
      address: 3
      gain_n_per_count: [0.01038, 0.0096, 0.01022, 0.01037, 0.00973, 0.00973, 0.00985, 0.00976]
      offset_counts: [40, -14, -17, -15, 9, -2, -38, 6]
    link4:
      address: 4
      gain_n_per_count: [0.00993, 0.01035, 0.00981, 0.00987, 0.01025, 0.01007, 0.01008, 0.01017]
      offset_counts: [-32, -1, 5, -1, 21, 0, -17, 21]
    link5:
      address: 5
      gain_n_per_count: [0.00998, 0.00974, 0.0098, 0.01035, 0.01036, 0.00989, 0.00992, 0.01004]
      offset_counts: [13, 6, 8, 34, -39, 17, -35, -17]
