# Force controller: the paper's values (Sec. 5.1, Table 1), generated from the
# ControllerParams / ActuatorParams defaults (test/ros/test_config_files.py checks they agree).
# Floats need a decimal point: a YAML 5 is an integer and is refused by a double parameter.
controller:
  ros__parameters:
    period: 0.01
    proxy_mass: 8.0
    proxy_viscosity: 10000.0
    stabilizer_enabled: true
    estimated_stiffness: 500000.0
    estimated_mass: 6.0
    estimated_deadtime: 0.3
    velocity_bound_min: -0.025
    velocity_creep_min: -0.0001
    velocity_creep_max: 0.0005
    velocity_bound_max: 0.02
    # Beyond the paper (docs/first-contact.md), all off: eq. (36) exactly.
    first_contact_guard: false
    force_deadband: 10.0
    estimate_stiffness: false
    estimate_deadtime: false
    contact_force_threshold: 60.0
    estimate_range: 5.0
    estimate_time_constant: 0.2
    actuator.Q: 0.000417
    actuator.A_h: 0.000804
    actuator.A_r: 0.00055
    actuator.P_hM: 2000000.0
    actuator.P_rM: 2000000.0
    actuator.P_M: 2000000.0
    actuator.u_b: 0.1
    actuator.a_ph: 1.9e-05
    actuator.a_pr: 1.9e-05
    actuator.a_th: 1.9e-05
    actuator.a_tr: 1.9e-05
    actuator.a_b: 8.2e-06
    actuator.C: 0.6
    actuator.rho: 880.0
    actuator.flow_gain: 1.0
    actuator.flow_gain_knee: 1.0
    sensor_timeout: 0.1
    start_armed: true
    lockstep: false
    target_scenario: ''
    diagnostics_period: 1.0
    warn_throttle: 1.0
