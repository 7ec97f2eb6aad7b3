# Thesis 8.1 (Table 8.1): self-tuning pole placement on the stirred tank heater (deflector
# on, Ts = 8 s): P = 1 - 0.85q^-1 (tau_CL about 49 s), C_c = 1 - 0.8q^-1.
/**:
  ros__parameters:
    sample_time_s: 8.0
plant:
  ros__parameters:
    plant: stirred_tank
    deflector: true
    seed: 2
controller:
  ros__parameters:
    controller_type: pp
    adaptive: true
    P: '1 - 0.85q^-1'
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
    C_e: '(1 - 0.9q^-1)^2'
    trace: 0.1
    gain_sign: 1
scenario:
  ros__parameters:
    duration_s: 2400.0
    setpoint_times_s: [0.0, 400.0, 1000.0, 1600.0]
    setpoint_values: [35.0, 40.0, 35.0, 38.0]
    events:
      - '750.0 plant inlet_flow_cm3_s 66.0'
      - '1300.0 plant inlet_flow_cm3_s 53.0'
