# The operations supervisor (thesis 10.1.2.1, proposed there, built here) on a deliberately
# destabilised loop: Rohrs' process F (Table 5.1, Ts = 0.1 s, unmodelled high-frequency
# dynamics) under GPC OH with N2 = 10 on its reduced first-order model
# (1 - 0.93q^-1, 0.145; Fig 5.19) and C_c = 1, which is unstable (N2 >= 34 is needed, 5.19).
# The monitor detects the growing oscillation after the first setpoint step, detunes N2 to the
# top of its bounds (20, still unstable), then switches to the backup PI (K_c = 0.2,
# tau_I = 1 s, integral on the setpoint only), restarted at the mean output; once the model
# predicts well and the design is stable it returns to adaptive control once (max_returns: 1)
# and, the loop going unstable again, falls back to the PI for good. The supervisor and the PI
# settings are this project's (test/test_supervisor.py::rohrs_run,
# test/test_supervisor_backup_ros.py).
/**:
  ros__parameters:
    sample_time_s: 0.1
plant:
  ros__parameters:
    plant: F
controller:
  ros__parameters:
    controller_type: gpc
    model_A: '1 - 0.93q^-1'
    model_B: '0.145'
    n1: 1
    n2: 10
    nu: 1
    lam: 0.0
    C_c: '1'
    backup:
      enabled: true
      K_c: 0.2
      tau_i_s: 1.0
      form: i_on_sp
      start_from: mean
supervisor:
  ros__parameters:
    enabled: true
    servo_knob: n2
    servo_objective: none
    regulatory_objective: none
    n2_bounds: [2, 20]
    detune_regulatory: false
    detune_step: .nan  # straight to the safe end N2 = 20 (the default: one step per detection)
    recovery_samples: 30
    growth_blocks: 2
    backup: true
    max_returns: 1
scenario:
  ros__parameters:
    duration_s: 150.0
    setpoint_times_s: [0.0, 2.0, 70.0, 110.0]
    setpoint_values: [0.0, 1.0, 0.0, 1.0]
