# The default demo: stirred tank heater without the inlet deflector (thesis 7.1, 10.4),
# self-tuning GPC Output Horizon with C_e = (1-0.8q^-1)^2 and C_c = 1-0.8q^-1, the performance
# supervisor on, setpoint steps and inlet-flow steps 53 <-> 66 cm3/s. Ts = 8 s, 2400 s.
#
# The default demo before issue 15, kept as test data (test_bag_cli, test_bag_ros, the fault
# tests and test_bag_reestimate assert on this run: 2400 s, N2 from 10, second-order model).
/**:
  ros__parameters:
    sample_time_s: 8.0
plant:
  ros__parameters:
    plant: stirred_tank
    deflector: false
    seed: 1
controller:
  ros__parameters:
    controller_type: gpc
    adaptive: true
    n1: 1
    n2: 10
    nu: 1
    lam: 0.0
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
    na: 2
    nb: 1
    C_e: '(1 - 0.8q^-1)^2'
    trace: 0.1
    gain_sign: 1
supervisor:
  ros__parameters:
    enabled: true
    servo_knob: n2
    servo_objective: rise_time
    rise_time_target_s: 80.0
    overshoot_limit: 0.2
    regulatory_objective: variance
    variance_target: 4.0
    na: 1
    start_sample: 60
    servo_window: 20
    monitor_start_sample: 20
scenario:
  ros__parameters:
    duration_s: 2400.0
    setpoint_times_s: [0.0, 400.0, 1000.0, 1600.0]
    setpoint_values: [35.0, 40.0, 35.0, 38.0]
    events:
      - '750.0 plant inlet_flow_cm3_s 66.0'
      - '1300.0 plant inlet_flow_cm3_s 53.0'
      - '2000.0 plant inlet_flow_cm3_s 66.0'
