# Thesis 10.4: the performance supervisor on the stirred tank heater (deflector on,
# Ts = 8 s, supervisor from 500 s, servo window 100 s, regulatory period 120 s).
/**:
  ros__parameters:
    sample_time_s: 8.0
plant:
  ros__parameters:
    plant: stirred_tank
    deflector: true
    seed: 7
controller:
  ros__parameters:
    controller_type: gpc
    adaptive: true
    n1: 1
    n2: 10
    nu: 1
    lam: 0.0
    C_c: '1 - 0.8q^-1'
    limits:
      u_min: 0.0
      u_max: 100.0
    startup:
      levels: [45.0, 55.0]
      period: 5
      n_samples: 20
estimator:
  ros__parameters:
    na: 1
    nb: 1
    C_e: '(1 - 0.8q^-1)^2'
    trace: 0.1
    gain_sign: 1
supervisor:
  ros__parameters:
    enabled: true
    servo_knob: n2
    servo_objective: rise_time
    rise_time_target_s: 80.0
    overshoot_limit: 0.2
    regulatory_objective: variance
    variance_target: 4.0
    na: 1
    start_sample: 62
    servo_window: 12
    regulatory_period: 15
    monitor_start_sample: 20
scenario:
  ros__parameters:
    duration_s: 3000.0
    setpoint_times_s: [0.0, 600.0, 1000.0, 1400.0, 1800.0, 2200.0]
    setpoint_values: [35.0, 40.0, 35.0, 40.0, 35.0, 38.0]
    events:
      - '2500.0 plant inlet_flow_cm3_s 66.0'
