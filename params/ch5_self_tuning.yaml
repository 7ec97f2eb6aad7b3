# Thesis 5.3 (Figs 5.12-5.16): self-tuning GPC DMF on Process C (third order, Ts = 1 s) with
# RLS, na = 3, nb = 2, b0 started at 1 (Fig. 5.12). The thesis uses K_p = 20: the plant
# factory has no gain setting yet, so this file runs the Table 5.1 gain of 1 (see report).
/**:
  ros__parameters:
    sample_time_s: 1.0
plant:
  ros__parameters:
    plant: C
    noise_std: 0.01
    seed: 3
controller:
  ros__parameters:
    controller_type: gpc
    adaptive: true
    n1: 1
    n2: 10
    nu: 4
    lam: 0.0
    P: '1 - 0.7q^-1'
    C_c: '(1 - 0.5q^-1)^3'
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
