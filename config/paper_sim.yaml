# The paper's simulated robot (Sect. 4, Table 2): six 0.2 m links, five universal joints (16 DOF
# with the 6-DOF virtual base). Servos 1-10 are listed so the whole simulated stack (mock bus,
# driver, dynamics) can run this robot too.
robot:
  name: paper_sim
  links:
    count: 6
    length_m: 0.2          # Table 2
    mass_kg: 0.25          # Table 2
    radius_m: 0.02         # the paper treats links as thin rods; a small radius keeps the axial
                           # inertia non-zero (a zero-radius rod chain is singular when straight)
  joint_limit_deg: 30.0
  servo_model:
    name: RX-64
    model_number: 64
    stall_torque_nm: 5.3
    rated_voltage_v: 18.5
    supply_voltage_v: 14.8
    no_load_speed_rpm: 64.0
    continuous_torque_fraction: 0.2
    peak_torque_fraction: 0.8
    thermal_time_constant_s: 60.0
    temperature_limit_c: 80.0         # the overheating alarm (RX-64 Temperature Limit, factory)
    ambient_c: 25.0                   # where the robot works: heating budgets start here
    continuous_rise_k: 24.6           # steady winding rise at the continuous rating (I²t 1)
  servos:
    - {id: 1, joint: joint1_h, sign: 1, zero_offset_deg: 0.0}
    - {id: 2, joint: joint1_v, sign: 1, zero_offset_deg: 0.0}
    - {id: 3, joint: joint2_h, sign: 1, zero_offset_deg: 0.0}
    - {id: 4, joint: joint2_v, sign: 1, zero_offset_deg: 0.0}
    - {id: 5, joint: joint3_h, sign: 1, zero_offset_deg: 0.0}
    - {id: 6, joint: joint3_v, sign: 1, zero_offset_deg: 0.0}
    - {id: 7, joint: joint4_h, sign: 1, zero_offset_deg: 0.0}
    - {id: 8, joint: joint4_v, sign: 1, zero_offset_deg: 0.0}
    - {id: 9, joint: joint5_h, sign: 1, zero_offset_deg: 0.0}
    - {id: 10, joint: joint5_v, sign: 1, zero_offset_deg: 0.0}
  ground:                     # Table 2
    stiffness_n_m: 800.0
    damping_n_s_m: 25.0
    friction_tangential_s_m: 0.3
    friction_normal_s_m: 0.6
    gravity_m_s2: 9.81
  # The simulated robot's plant (fumsnake_sim: MuJoCo behind the mock servos and link boards).
  # Deliberately NOT the paper's ground above: MuJoCo's own soft Coulomb contact between the link
  # shells (capsules of radius_m) and the floor, so the model is checked against an independent
  # engine, as it will be against the real ground.
  sim:
    timestep_s: 0.001              # physics step (the servos' control loop runs at the same rate)
    friction_along: 0.3             # Coulomb coefficient sliding along the link axis
    friction_across: 0.6            # ... across it (the ratio of Table 2: C_n = 2 C_t)
    obstacle_friction: 0.5         # against the scene's bodies (walls, boxes), isotropic
    contact_timeconst_s: 0.01      # soft contact (MuJoCo solref): time constant, s
    contact_dampratio: 1.0         # ... and damping ratio
    servo:                         # the RX-64 behind its ratings (servo_model above)
      stall_current_a: 2.6         # at rated_voltage_v (ROBOTIS: 5.3 N·m at 18.5 V, 2.6 A)
      thermal_resistance_k_w: 20.0 # winding temperature rise per W of I²R heat, steady state:
                                   # the Temperature Limit (80 °C) is reached at ~0.3 x stall RMS
      ambient_c: 25.0
      armature_kg_m2: 0.003        # rotor inertia (coreless Maxon, ~0.8 g·cm²) x 200² gear ratio
      gear_friction_nm: 0.1        # back-drive friction of the metal gear train, output side
