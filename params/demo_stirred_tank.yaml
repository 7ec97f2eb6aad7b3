# The default demo (`make demo`): the thesis' own supervisor run, Figure 10.7 (10.4). The
# stirred tank heater without the inlet deflector (noise sigma 0.6 degC), T/C 1, Ts = 8 s;
# self-tuning GPC Output Horizon from the poor N2 = 5, C_c = 1; first-order model, trace 0.1,
# C_e = (1 - 0.8q^-1)^2; the performance supervisor from 500 s (100 s servo windows, C_c every
# 120 s of regulation) seeks tau63 = 30 s and var(u) = 0.25; inlet flow 53 -> 66 cm3/s for 200 s
# during a 40 degC period. The setpoint schedule is this project's (params/supervisor_10_4.yaml).
#
# Estimator (docs/supervisor.md, "Estimates on the noisy tank"): trace 0.1 in degC and % with
# this noise gives the constant-trace forgetting factor a median of 0.76 (a memory of 4 samples,
# 33 s, against a 48 s plant), and b0 wanders 0.0001-0.5. Here the forgetting factor is bounded
# at 0.98 (memory >= 50 samples, 400 s), the x10 inflation at setpoint changes is off, and a
# pole slower than 0.97 (tau > 263 s, 5.5x the open-loop tau) is rejected as unrealistic
# (10.1.2.2); the monitor's floors are measured on the loop (no error_floor/du_floor here).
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
    controller_type: gpc
    adaptive: true
    n1: 1
    n2: 5
    nu: 1
    lam: 0.0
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
    servo_knob: n2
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
