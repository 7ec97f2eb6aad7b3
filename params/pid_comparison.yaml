# PID comparison run: a velocity PI(D) on the stirred tank heater (deflector on, Ts = 8 s),
# K_c = 1.2 %/degC, tau_I = 60 s, with the same setpoint and inlet-flow steps.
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
    controller_type: pid
    K_c: 1.2
    tau_i_s: 60.0
    tau_d_s: 0.0
    form: error
    limits:
      u_min: 0.0
      u_max: 100.0
scenario:
  ros__parameters:
    duration_s: 2400.0
    setpoint_times_s: [0.0, 400.0, 1000.0, 1600.0]
    setpoint_values: [35.0, 40.0, 35.0, 38.0]
    events:
      - '750.0 plant inlet_flow_cm3_s 66.0'
      - '1300.0 plant inlet_flow_cm3_s 53.0'
