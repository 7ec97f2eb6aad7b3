# Process C (thesis 5.2.1) under GPC OH on its exact model (model_from_plant; N2 = 10,
# C_c = 1 - 0.8q^-1: stable), output noise sigma 0.05, the performance supervisor's monitor only
# (no tuning): a setpoint step at 5 s, input load steps of 0.3 at 100 s and back at 130 s
# (scenario events on the plant). The monitor restarts its trend at each event
# (Supervisor.note_disturbance) and holds off its level test until the load response has come
# and settled: no decision. Without the restart (a node stack whose supervisor does not know of
# the events) the first load response reads as a burst: instability at sample 104, detune,
# and u differs from sample 105 on. test_ros_nodes compares the node stack with the
# in-process run over these 150 samples.
/**:
  ros__parameters:
    sample_time_s: 1.0
plant:
  ros__parameters:
    plant: C
    noise_std: 0.05
    seed: 0
controller:
  ros__parameters:
    controller_type: gpc
    model_from_plant: true
    n1: 1
    n2: 10
    nu: 1
    lam: 0.0
    C_c: '1 - 0.8q^-1'
supervisor:
  ros__parameters:
    enabled: true
    servo_knob: n2
    servo_objective: none
    regulatory_objective: none
    na: 3
scenario:
  ros__parameters:
    duration_s: 150.0
    setpoint_times_s: [0.0, 5.0]
    setpoint_values: [0.0, 1.0]
    events:
      - '100.0 plant input_disturbance 0.3'
      - '130.0 plant input_disturbance 0.0'
