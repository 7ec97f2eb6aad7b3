# params/ch5_exact_model_oh.yaml (the exact model of the time-varying Process C, 5.2.4) with the
# performance supervisor on: its model is plant/true_model (model_from_plant), which the node
# stack's supervisor takes as the in-process loop hands it (issue 15 item 8). In 150 samples:
# n2 10 -> 18 at sample 45, 18 -> 31 at 90, then 'target out of reach' at 135 (judged on the
# model, holding N2 at 50: without the model the supervisor would go on raising n2 by its
# adjustment law); test_ros_nodes compares the node stack with the in-process run over those
# 150 samples.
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
    nu: 1
    lam: 0.0
supervisor:
  ros__parameters:
    enabled: true
    servo_knob: n2
    servo_objective: rise_time
    rise_time_target_s: 30.0
    regulatory_objective: none
    na: 1
    start_sample: 5
    servo_window: 40
scenario:
  ros__parameters:
    duration_s: 300.0
    setpoint_times_s: [0.0, 5.0, 50.0, 95.0, 140.0, 185.0, 230.0]
    setpoint_values: [0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0]
