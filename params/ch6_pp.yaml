# Thesis chapter 6: self-tuning pole placement on Process C (Ts = 1 s), first-order desired
# closed loop P = 1 - 0.8q^-1 (tau_CL = 4.5 s) and C_c = (1 - 0.5q^-1)^3.
/**:
  ros__parameters:
    sample_time_s: 1.0
plant:
  ros__parameters:
    plant: C
    noise_std: 0.01
    seed: 4
controller:
  ros__parameters:
    controller_type: pp
    adaptive: true
    P: '1 - 0.8q^-1'
    C_c: '(1 - 0.5q^-1)^3'
    limits:
      u_min: -20.0
      u_max: 20.0
estimator:
  ros__parameters:
    na: 3
    nb: 2
    C_e: '(1 - 0.5q^-1)^3'
    trace: 100.0
    gain_sign: 1
scenario:
  ros__parameters:
    duration_s: 400.0
    setpoint_times_s: [0.0, 20.0, 120.0, 220.0, 320.0]
    setpoint_values: [0.0, 1.0, 0.0, 1.0, 0.0]
    events:
      - '270.0 plant input_disturbance 0.1'
