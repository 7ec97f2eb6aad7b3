"""Thesis 10.3: the performance tuner on Process C in simulation (Figs 10.3-10.6).

Set-up as in 10.3 (digest 2.8): Process C simulated as ``A y = B u(t-1) + d_u + A v``
(10.3.1), ``σ_v = 0.05``, input steps d_u = 0.02 from 40 to 80 samples after each upward
setpoint change; first-order model (na = 1, nb = 0) by constant-trace RLS, trace 0.02,
``C_e = (1 - 0.9q^-1)^2``; 25-sample open-loop start-up (u switched 1/0 every 5 samples,
7.2.3); tuner from sample 100, 20-sample servo windows, regulatory knob every 30 samples.

Not given by the thesis, chosen here: the setpoints (square wave 0 -> 1 -> 0, one change
every 100 samples, the first at sample 150 so that the regulatory knob has acted twice
before the first setpoint step: with C_c = 1 - 0.8q^-1 and N2 = 5 the adaptive loop diverges
within 20 samples of a step, see test_initial_settings_diverge_without_supervision), the
filter constants λ_um = λ_uv = 0.5 ("< 0.9"), the run length 4000 samples, and judging the
result on the second half of the run.

Tolerances: servo and variance targets are met when the *median* of the measurements of the
second half lies within ±25 % of the target. Single measurements scatter by about ±40 %
(noise σ = 0.05 over 20-sample windows; S_u² over 30 samples), and the tuner with k = 1
follows each of them, so a per-measurement tolerance would test the noise, not the tuner.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gpc_ros.contracts import PlantSample
from gpc_ros.estimation import EstimatorConfig, RecursiveEstimator
from gpc_ros.gpc import GPCController, preset
from gpc_ros.pole_placement import PPConfig, PPController
from gpc_ros.poly import zoh_discretize
from gpc_ros.simulator import ClosedLoop, Schedule, StartupSequence
from gpc_ros.supervisor import Supervisor, SupervisorConfig

A_C, B_C = zoh_discretize([1.0], [15.0, 23.0, 9.0, 1.0], 1.0)  # Process C (Table 5.1)
N = 4000
STARTUP = StartupSequence(levels=(1.0, 0.0), period=5, n_samples=25)


class ProcessC:
    """``A y(t) = B u(t-1) + d_u(t) + A v(t)`` (10.3.1); local stand-in for plant_sim."""

    def __init__(self, d_u: np.ndarray, *, sigma: float = 0.05, seed: int = 0) -> None:
        self.d_u, self.sigma, self.seed = d_u, sigma, seed

    @property
    def sample_time_s(self) -> float:
        return 1.0

    def reset(self) -> PlantSample:
        self.rng = np.random.default_rng(self.seed)
        self.x, self.u, self.t = [0.0] * 4, [0.0] * 4, 0
        return PlantSample(y=self.sigma * self.rng.standard_normal(), u_applied=0.0)

    def step(self, u: float) -> PlantSample:
        self.u = [u, *self.u[:-1]]
        self.t += 1
        d = float(self.d_u[self.t]) if self.t < self.d_u.size else 0.0
        x = sum(b * self.u[i] for i, b in enumerate(B_C)) + d
        x -= sum(A_C[i] * self.x[i - 1] for i in range(1, A_C.size))
        self.x = [x, *self.x[:-1]]
        return PlantSample(y=x + self.sigma * self.rng.standard_normal(), u_applied=u)


def scenario(n: int = N, first: int = 150) -> tuple[Schedule, np.ndarray]:
    setpoints, d_u = [(0, 0.0)], np.zeros(n + 1)
    for i, t in enumerate(range(first, n, 100)):
        up = i % 2 == 0
        setpoints.append((t, 1.0 if up else 0.0))
        if up:
            d_u[t + 40 : t + 80] = 0.02
    return Schedule(n_samples=n, setpoints=setpoints), d_u


def estimator() -> RecursiveEstimator:
    return RecursiveEstimator(EstimatorConfig(na=1, nb=0, C_e=(1.0, -1.8, 0.81), trace=0.02))


def run(controller: str, *, objective: str = 'rise_time', seed: int = 0):  # type: ignore[no-untyped-def]
    schedule, d_u = scenario()
    if controller == 'oh':
        cc = preset('oh', na=1, nb=0, n2=5, C_c=np.array([1.0, -0.8]))
        ctrl, knob = GPCController(cc), 'n2'
    else:
        cc = PPConfig(P=np.array([1.0, -0.8]), C_c=np.array([1.0, -0.8]))
        ctrl, knob = PPController(cc), 'tau_p'
    spec = (
        {'rise_time_target_s': 6.0}
        if objective == 'rise_time'
        else {'servo_objective': 'min_rise_time', 'overshoot_limit': 0.2}
    )
    cfg = SupervisorConfig(
        servo_knob=knob,  # type: ignore[arg-type]
        variance_target=0.01,
        monitor_start_sample=25,
        **spec,  # type: ignore[arg-type]
    )
    sup = Supervisor(cfg, cc)
    loop = ClosedLoop(ProcessC(d_u, seed=seed), ctrl, estimator=estimator(), supervisor=sup,
                      startup=STARTUP)  # fmt: skip
    return sup, loop.run(schedule)


def second_half(sup: Supervisor) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ms = [m for m in sup.servo_measurements if m.sample > N // 2]
    window = sup.config.servo_window * sup.config.sample_time_s
    rise = np.array([min(m.rise_time_s, window) for m in ms])  # not reached: the window
    over = np.array([m.overshoot for m in ms])
    var = np.array([v for t, v in sup.variance_measurements if t > N // 2])
    return rise, over, var


def test_initial_settings_diverge_without_supervision() -> None:
    """Why the first setpoint step comes at 150: N2 = 5, C_c = 1 - 0.8q^-1 diverge here.

    The thesis calls these settings oscillatory (Fig 10.3). With the project's estimator the
    first-order estimate drifts toward an integrator (a1 -> -1) under the oscillation and b0
    collapses, after which the loop diverges; the thesis' estimator evidently did not.
    """
    schedule, d_u = scenario(400, first=100)
    cc = preset('oh', na=1, nb=0, n2=5, C_c=np.array([1.0, -0.8]))
    rec = ClosedLoop(ProcessC(d_u), GPCController(cc), estimator=estimator(), startup=STARTUP).run(
        schedule
    )
    assert np.nanmax(np.abs(rec.y)) > 100.0


def test_gpc_oh_meets_rise_time_and_variance_targets() -> None:
    """Fig 10.3: from N2 = 5, C_c = 1 - 0.8q^-1 to τ63 = 6 samples and S_u² = 0.01.

    Measured (seed 0): median τ63 5.3 samples, median S_u² 0.0098, final N2 17, c1 0.82;
    the instability monitor detuned the loop 3 times (the first right after the first step).
    """
    sup, rec = run('oh')
    rise, _, var = second_half(sup)
    assert np.median(rise) == pytest.approx(6.0, rel=0.25)
    assert np.median(var) == pytest.approx(0.01, rel=0.25)
    assert sup.state.servo_knob > 5  # N2 increased, as in Fig 10.3d
    assert np.abs(rec.y[N // 2 :]).max() < 3.0


def test_pp_detunes_beyond_the_model_free_pole() -> None:
    """Fig 10.5: PP from p1 = c1 = 0.8 with τ63 = 6 samples and S_u² = 0.01.

    The model-free design would use p1 = e^{-1/6} = 0.846; the tuner detunes beyond it
    because of the mismatch, as the thesis reports. Measured (seed 0): median τ63 4.98,
    median S_u² 0.0101, median p1 of the servo adjustments of the second half 0.902 (the
    thesis 0.87, see the next test); 7 detunes by the instability monitor.
    """
    sup, _ = run('pp')
    rise, _, var = second_half(sup)
    assert np.median(rise) == pytest.approx(6.0, rel=0.25)
    assert np.median(var) == pytest.approx(0.01, rel=0.25)
    p1 = np.array([-d.changes['P'][1] for d in sup.decisions if d.kind == 'servo'])
    p1 = p1[len(p1) // 2 :]
    assert np.median(p1) > math.exp(-1 / 6)


@pytest.mark.xfail(
    strict=True,
    reason='thesis p1 = 0.87 not reproduced: median p1 of the second half is 0.90-0.92 '
    '(4 seeds); the mismatch of the first-order estimate here is larger than in the thesis',
)
def test_pp_final_pole_matches_thesis() -> None:
    """±0.03 around 0.87: half the gap between the thesis value and e^{-1/6} = 0.846 plus the
    ±0.02 reading accuracy of the value from the thesis text/figure."""
    sup, _ = run('pp')
    p1 = np.array([-d.changes['P'][1] for d in sup.decisions if d.kind == 'servo'])
    assert np.median(p1[len(p1) // 2 :]) == pytest.approx(0.87, abs=0.03)


@pytest.mark.xfail(
    strict=True,
    reason='overshoot objective not met: the adaptive OH loop goes unstable before its '
    'overshoot reaches 20 %; the instability monitor then detunes it (median overshoot 0)',
)
def test_gpc_oh_overshoot_objective() -> None:
    """Fig 10.4: fastest response with overshoot <= 20 %: the median overshoot of the second
    half within 0.2 ± 0.05 (the fitted overshoot's noise RMS is 0.024, test_supervisor)."""
    sup, _ = run('oh', objective='overshoot')
    _, over, _ = second_half(sup)
    assert np.median(over) == pytest.approx(0.2, abs=0.05)
