# The comparison case of params/constrained_valve.yaml (issue 17, docs/constrained-gpc.md): the
# same run without constraints.*, so the self-tuning GPC computes the unconstrained move and
# limits.* clips it to the valve's 0-100 % and 15 %/sample, with anti-windup by the applied
# increment. Everything else must equal constrained_valve.yaml (a test checks it).
/**:
  ros__parameters:
    sample_time_s: 8.0
plant:
  ros__parameters:
    plant: stirred_tank
    deflector: true
    seed: 0
controller:
  ros__parameters:
    controller_type: gpc
    adaptive: true
    n1: 1
    n2: 10
    nu: 3
    lam: 0.0
    C_c: '1'
    limits:
      u_min: 0.0
      u_max: 100.0
      du_max: 15.0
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
    enabled: false
scenario:
  ros__parameters:
    duration_s: 1600.0
    setpoint_times_s: [0.0, 400.0, 1000.0]
    setpoint_values: [35.0, 48.0, 28.0]
