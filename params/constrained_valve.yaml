# Constrained GPC (issue 17, docs/constrained-gpc.md): the stirred tank heater's valve (0-100 %)
# with a rate limit of 15 %/sample, driven to its ends by large setpoint steps (35 -> 48 -> 28
# degC). Self-tuning: first-order model estimated every sample (the demo's estimator), GPC
# N2 = 10, NU = 3, λ = 0, C_c = 1; the supervisor is off so that only the law differs from
# params/constrained_valve_clipped.yaml (the same file without constraints.*: the unconstrained
# move clipped to limits.* with anti-windup). With the deflector on (noise sigma 0.08 degC).
#
#   gpc-ros run constrained_valve --in-process --out bags/valve-qp
#   gpc-ros run constrained_valve_clipped --in-process --out bags/valve-clip
#   gpc-ros bag compare bags/valve-qp bags/valve-clip --plot bags/valve.png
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
    constraints:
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
