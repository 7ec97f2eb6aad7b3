# PID comparison run on the interacting tanks (reverse acting: K_c < 0), Ts = 8 s.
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
    controller_type: pid
    K_c: -0.2
    tau_i_s: 200.0
    limits:
      u_min: 0.0
      u_max: 100.0
scenario:
  ros__parameters:
    duration_s: 3200.0
    setpoint_times_s: [0.0, 400.0, 1200.0, 2000.0]
    setpoint_values: [18.0, 16.0, 18.0, 17.0]
    events:
      - '1600.0 plant inter_tank_resistance 1.2'
