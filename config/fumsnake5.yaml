# FUM-Snake 5 as built for this stack: five 0.2 m links joined by four universal joints, each
# universal joint driven by two Dynamixel RX-64 servos (eight servos, IDs 1-8).
# Every fumsnake node reads this file through fumsnake_description.robot_config.load_robot_config;
# a robot with more modules is a change of `links.count` and `servos`, not of code.
# Units: SI, except angles in degrees where the key says `_deg`.
robot:
  name: fumsnake5
  links:
    count: 5               # modules; joints are derived: joint<i>_h, joint<i>_v, i = 1 .. count-1
    length_m: 0.2          # paper Sect. 5: eight equal links, 1600 mm in total
    mass_kg: 0.8375        # paper Sect. 5: 6.7 kg over eight modules (motors, boards, case)
    radius_m: 0.07         # paper Sect. 5: 140 mm wide and high when flat
  joint_limit_deg: 30.0    # custom universal joints: +/-30 deg (paper Sect. 6)
  servo_model:
    name: RX-64
    model_number: 64
    stall_torque_nm: 5.3          # at rated_voltage_v (ROBOTIS e-Manual)
    rated_voltage_v: 18.5
    supply_voltage_v: 14.8        # ROBOTIS recommended supply; torque scales with voltage
    no_load_speed_rpm: 64.0       # at rated_voltage_v
    continuous_torque_fraction: 0.2   # ROBOTIS: design for <= 1/5 of stall torque continuously
    peak_torque_fraction: 0.8         # short peaks above this fraction of stall are an error
    thermal_time_constant_s: 60.0     # servo heating time constant (I²t over-current estimate;
                                      # the mock bus's temperature model uses the same 60 s)
    temperature_limit_c: 80.0         # the overheating alarm (RX-64 Temperature Limit, factory)
    ambient_c: 25.0                   # where the robot works: heating budgets start here
    continuous_rise_k: 24.6           # steady winding rise at the continuous rating (I²t 1)
  # One entry per servo. `joint` is the joint it drives (tail = 1; `_h` bends in the ground plane,
  # `_v` lifts; DH order puts _h first). `sign` maps joint angle to servo angle (+1 or -1);
  # `zero_offset_deg` is the servo angle, relative to its 150 deg centre, at joint angle zero.
  servos:
    - {id: 1, joint: joint1_h, sign: 1, zero_offset_deg: 0.0}
    - {id: 2, joint: joint1_v, sign: 1, zero_offset_deg: 0.0}
    - {id: 3, joint: joint2_h, sign: 1, zero_offset_deg: 0.0}
    - {id: 4, joint: joint2_v, sign: 1, zero_offset_deg: 0.0}
    - {id: 5, joint: joint3_h, sign: 1, zero_offset_deg: 0.0}
    - {id: 6, joint: joint3_v, sign: 1, zero_offset_deg: 0.0}
    - {id: 7, joint: joint4_h, sign: 1, zero_offset_deg: 0.0}
    - {id: 8, joint: joint4_v, sign: 1, zero_offset_deg: 0.0}
  ground:                     # paper Eqs. 5-6, constants of Table 2
    stiffness_n_m: 800.0      # k
    damping_n_s_m: 25.0       # d
    friction_tangential_s_m: 0.3   # C_t: F_t = -C_t N v_t
    friction_normal_s_m: 0.6       # C_n: F_n = -C_n N v_n
    gravity_m_s2: 9.81
  # The simulated robot's plant (fumsnake_sim: MuJoCo behind the mock servos and link boards).
  # Deliberately NOT the paper's ground above: MuJoCo's own soft Coulomb contact between the link
  # shells (capsules of radius_m) and the floor, so the model is checked against an independent
  # engine, as it will be against the real ground.
  sim:
    timestep_s: 0.001              # physics step (the servos' control loop runs at the same rate)
    friction_along: 0.3             # Coulomb coefficient sliding along the link axis
    friction_across: 0.5            # ... across it (the shell slides more easily along than across)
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
