# Thesis 10.3: the performance supervisor on a simulated loop: self-tuning GPC OH on
# Process B (Ts = 1 s), N2 tuned to a 63 % rise time of 8 s, C_c to a control variance.
/**:
  ros__parameters:
    sample_time_s: 1.0
plant:
  ros__parameters:
    plant: B
    noise_std: 0.02
    seed: 6
controller:
  ros__parameters:
    controller_type: gpc
    adaptive: true
    n1: 1
    n2: 5
    nu: 1
    lam: 0.0
    C_c: '(1 - 0.7q^-1)^2'
estimator:
  ros__parameters:
    na: 2
    nb: 1
    C_e: '(1 - 0.7q^-1)^2'
    trace: 10.0
    gain_sign: 1
supervisor:
  ros__parameters:
    enabled: true
    servo_knob: n2
    servo_objective: rise_time
    rise_time_target_s: 8.0
    regulatory_objective: variance
    variance_target: 0.001
    na: 2
    start_sample: 100
    servo_window: 20
    regulatory_period: 30
scenario:
  ros__parameters:
    duration_s: 800.0
    setpoint_times_s: [0.0, 120.0, 220.0, 320.0, 420.0, 520.0, 620.0, 720.0]
    setpoint_values: [0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0]
