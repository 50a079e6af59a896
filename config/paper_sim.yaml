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
