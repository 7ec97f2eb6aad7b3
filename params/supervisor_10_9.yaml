# Thesis 10.4.2 (Fig 10.9): the performance supervisor on self-tuning pole placement, the
# simulated stirred tank heater without the deflector (noise sigma 0.6 degC), T/C 1, Ts = 8 s;
# from the poor P = 1 - 0.5q^-1, C_c = 1 (the loop looks unstable) the tuner (on after 500 s,
# 100 s servo windows, C_c every 120 s of regulation) seeks tau63 = 30 s and var(u) = 0.25 by
# the continuous-time roots of P and C_c; the thesis ends near p1 = 0.88 (L3985; 0.77 without
# mismatch). First-order model, trace 0.1, C_e = (1 - 0.8q^-1)^2, inlet flow 53 -> 66 cm3/s for
# 200 s during a 40 degC period. The setpoint schedule and the estimator remedy are those of
# params/demo_stirred_tank.yaml (Figure 10.7); docs/supervisor.md, "One overshoot", has the
# final pole over 10 seeds with each servo measurement.
/**:
  ros__parameters:
    sample_time_s: 8.0
plant:
  ros__parameters:
    plant: stirred_tank
    deflector: false
    seed: 0
controller:
  ros__parameters:
    controller_type: pp
    adaptive: true
    P: '1 - 0.5q^-1'
    C_c: '1'
    limits:
      u_min: 0.0
      u_max: 100.0
    startup:
      levels: [55.0, 45.0]
      period: 5
      n_samples: 25
estimator:
  ros__parameters:
    na: 1
    nb: 0
    C_e: '(1 - 0.8q^-1)^2'
    trace: 0.1
    gain_sign: 1
    require_stable_A: true
    stable_radius: 0.97
    forgetting_min: 0.98
    setpoint_factor: 1.0
supervisor:
  ros__parameters:
    enabled: true
    servo_knob: tau_p
    servo_objective: rise_time
    rise_time_target_s: 30.0
    regulatory_objective: variance
    variance_target: 0.25
    na: 1
    start_sample: 63
    servo_window: 12
    regulatory_period: 15
    monitor_start_sample: 25
    detune_step: 0.5
    settle_before_level: true
scenario:
  ros__parameters:
    duration_s: 12000.0
    setpoint_times_s: [0.0, 600.0, 1080.0, 1560.0, 2040.0, 2520.0, 3000.0, 3480.0, 3960.0, 4440.0, 4920.0, 5400.0, 5880.0, 6360.0, 6840.0, 7320.0, 7800.0, 8280.0, 8760.0, 9240.0, 9720.0, 10200.0, 10680.0, 11160.0, 11640.0]
    setpoint_values: [35.0, 40.0, 35.0, 40.0, 35.0, 40.0, 35.0, 40.0, 35.0, 40.0, 35.0, 40.0, 35.0, 40.0, 35.0, 40.0, 35.0, 40.0, 35.0, 40.0, 35.0, 40.0, 35.0, 40.0, 35.0]
    events:
      - '1760.0 plant inlet_flow_cm3_s 66.0'
      - '1960.0 plant inlet_flow_cm3_s 53.0'
