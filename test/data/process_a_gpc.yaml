# Test scenario owned by test_run*.py: Process A (thesis 5.2.1) under self-tuning GPC (Output
# Horizon, N2 = 10), a setpoint step up and down, 200 samples.
/**:
  ros__parameters:
    sample_time_s: 1.0
plant:
  ros__parameters:
    plant: A
controller:
  ros__parameters:
    controller_type: gpc
    adaptive: true
    n2: 10
    startup:
      levels: [0.0, 1.0]
      period: 5
      n_samples: 20
estimator:
  ros__parameters:
    na: 1
    nb: 1
scenario:
  ros__parameters:
    duration_s: 200.0
    setpoint_times_s: [0.0, 50.0, 130.0]
    setpoint_values: [0.0, 1.0, -0.5]
