# Thesis 7.5 (Table 7.6): self-tuning GPC OH on the interacting tanks (level of tank 1,
# air-to-close valve: negative gain), Ts = 8 s, steps around 18 cm and the standard
# disturbance (inter-tank resistance 1 -> 1.2).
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
    controller_type: gpc
    adaptive: true
    n1: 1
    n2: 10
    nu: 1
    lam: 0.0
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
      - '2600.0 plant inter_tank_resistance 1.0'
