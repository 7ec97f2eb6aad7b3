# Thesis 10.3 (Fig 10.3): the performance supervisor on self-tuning GPC OH, simulated Process C
# (Table 5.1, Ts = 1 s, output noise sigma 0.05, input steps 0.02 from 40 to 80 samples after
# each upward setpoint change), first-order model by constant-trace RLS (trace 0.02, C_e = (1 -
# 0.9q^-1)^2) with the realism checks of 10.1.2.2 (gain sign and range, stable A); from N2 = 5,
# C_c = 1 - 0.8q^-1 the tuner (from sample 100, 20-sample servo windows, regulatory knob every
# 30 samples) seeks a 63 % rise time of 6 samples and var(u) = 0.01. The setpoint square wave
# and the monitor settings are this project's (test/test_supervisor_sim.py).
/**:
  ros__parameters:
    sample_time_s: 1.0
plant:
  ros__parameters:
    plant: C
    noise_std: 0.05
    seed: 0
controller:
  ros__parameters:
    controller_type: gpc
    adaptive: true
    n1: 1
    n2: 5
    nu: 1
    lam: 0.0
    C_c: '1 - 0.8q^-1'
    startup:
      levels: [1.0, 0.0]
      period: 5
      n_samples: 25
estimator:
  ros__parameters:
    na: 1
    nb: 0
    C_e: '(1 - 0.9q^-1)^2'
    trace: 0.02
    gain_sign: 1
    gain_min: 0.1
    gain_max: 10.0
    require_stable_A: true
supervisor:
  ros__parameters:
    enabled: true
    servo_knob: n2
    servo_objective: rise_time
    rise_time_target_s: 6.0
    regulatory_objective: variance
    variance_target: 0.01
    na: 1
    start_sample: 100
    servo_window: 20
    regulatory_period: 30
    monitor_start_sample: 25
    detune_step: 0.5
    du_floor: 0.3
    settle_before_level: true
scenario:
  ros__parameters:
    duration_s: 2000.0
    setpoint_times_s: [0.0, 150.0, 250.0, 350.0, 450.0, 550.0, 650.0, 750.0, 850.0, 950.0, 1050.0, 1150.0, 1250.0, 1350.0, 1450.0, 1550.0, 1650.0, 1750.0, 1850.0, 1950.0]
    setpoint_values: [0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0]
    events:
      - '190.0 plant input_disturbance 0.02'
      - '230.0 plant input_disturbance 0.0'
      - '390.0 plant input_disturbance 0.02'
      - '430.0 plant input_disturbance 0.0'
      - '590.0 plant input_disturbance 0.02'
      - '630.0 plant input_disturbance 0.0'
      - '790.0 plant input_disturbance 0.02'
      - '830.0 plant input_disturbance 0.0'
      - '990.0 plant input_disturbance 0.02'
      - '1030.0 plant input_disturbance 0.0'
      - '1190.0 plant input_disturbance 0.02'
      - '1230.0 plant input_disturbance 0.0'
      - '1390.0 plant input_disturbance 0.02'
      - '1430.0 plant input_disturbance 0.0'
      - '1590.0 plant input_disturbance 0.02'
      - '1630.0 plant input_disturbance 0.0'
      - '1790.0 plant input_disturbance 0.02'
      - '1830.0 plant input_disturbance 0.0'
      - '1990.0 plant input_disturbance 0.02'
      - '2030.0 plant input_disturbance 0.0'
