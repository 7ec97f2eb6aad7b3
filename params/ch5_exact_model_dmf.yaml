# Thesis 5.2.4: GPC DMF with the exact model of the time-varying Process C (Table 5.4):
# delay added at 150, gain x100 at 250, dynamics change at 350, unstable at 450. Ts = 1 s.
/**:
  ros__parameters:
    sample_time_s: 1.0
plant:
  ros__parameters:
    plant: C_time_varying
controller:
  ros__parameters:
    controller_type: gpc
    model_from_plant: true
    n1: 1
    n2: 10
    nu: 4
    lam: 0.0
    P: '1 - 0.7q^-1'
scenario:
  ros__parameters:
    duration_s: 550.0
    setpoint_times_s: [0.0, 10.0, 60.0, 110.0, 160.0, 210.0, 260.0, 310.0, 360.0, 410.0, 460.0, 510.0]
    setpoint_values: [0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0]
