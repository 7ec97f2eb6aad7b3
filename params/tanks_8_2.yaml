# Thesis 8.2: self-tuning pole placement on the interacting tanks, Ts = 8 s,
# P = 1 - 0.9q^-1 (tau_CL about 76 s), C_c = (1 - 0.8q^-1)^2.
/**:
  ros__parameters:
    sample_time_s: 8.0
plant:
  ros__parameters:
    plant: tanks
    noise_std_cm: 0.05
    seed: 5
controller:
  ros__parameters:
    controller_type: pp
    adaptive: true
    P: '1 - 0.9q^-1'
    C_c: '(1 - 0.8q^-1)^2'
    limits:
      u_min: 0.0
      u_max: 100.0
    startup:
      levels: [51.0, 53.0]
      period: 5
      n_samples: 20
estimator:
  ros__parameters:
    na: 2
    nb: 1
    C_e: '(1 - 0.8q^-1)^2'
    trace: 1.0
    gain_sign: -1
scenario:
  ros__parameters:
    duration_s: 3200.0
    setpoint_times_s: [0.0, 400.0, 1200.0, 2000.0]
    setpoint_values: [18.0, 16.0, 18.0, 17.0]
    events:
      - '1600.0 plant inter_tank_resistance 1.2'
