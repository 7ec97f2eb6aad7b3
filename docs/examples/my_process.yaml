# Self-tuning GPC of an outside plant (docs/outside-plant.md): no plant section (or
# plant: external), no setpoint schedule (the operator's: gpc-ros param set /scenario setpoint X,
# or Float64 on the setpoint topic), no duration (until Ctrl-C; --duration S to stop).
/**:
  ros__parameters:
    sample_time_s: 0.5
controller:
  ros__parameters:
    controller_type: gpc
    adaptive: true
    n1: 1
    n2: 10
    nu: 1
    C_c: '1 - 0.8q^-1'
    limits:
      u_min: -5.0
      u_max: 5.0
    startup:          # an open-loop excitation while the model is learnt
      levels: [0.5, 0.0]
      period: 6
      n_samples: 24
estimator:
  ros__parameters:
    na: 1
    nb: 1
    C_e: '(1 - 0.9q^-1)^2'
    trace: 0.02
