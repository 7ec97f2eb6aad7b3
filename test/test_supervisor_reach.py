"""The supervisor judges its servo target on the model: reachable range, held knob, N2 floor.

Issue 15 item 1. Output Horizon (4.2) ranges from the lowest admissible N2 (N_min of 4.2.6,
at least the dead time + 1) to mean-level control, whose closed loop has the model's
open-loop poles (Appendix A): a rise-time target slower than the mean-level response cannot
be met, and the adjustment law (10.2.2) would walk N2 to its clamp.
"""

from __future__ import annotations

import numpy as np
import pytest

from gpc_ros.control.gpc import minimum_horizon
from gpc_ros.control.gpc_controller import GPCController
from gpc_ros.control.gpc_tuning import preset
from gpc_ros.core.contracts import PlantSample
from gpc_ros.sim.simulator import ClosedLoop, Schedule
from gpc_ros.supervision import reach
from gpc_ros.supervision.config import SupervisorConfig
from gpc_ros.supervision.supervisor import Supervisor

# Process A (Table 5.1): 1/(1 + 10 s), T_s = 1 s; open-loop τ63 = 10 s (+1 sample of the
# q^-1 of B u(t-1)), so OH's slowest (mean-level) rise time is about 11 s.
A_A, B_A = np.array([1.0, -0.9048]), np.array([0.0952])


class ExactPlant:
    """``A y(t) = B u(t-1)``, noise-free: the plant is the model."""

    sample_time_s = 1.0

    def __init__(self, A: np.ndarray, B: np.ndarray) -> None:
        self.A, self.B = A, B

    def reset(self) -> PlantSample:
        self.y = [0.0] * self.A.size
        self.u = [0.0] * self.B.size
        return PlantSample(y=0.0, u_applied=0.0)

    def step(self, u: float) -> PlantSample:
        self.u = [u, *self.u[:-1]]
        y = float(np.dot(self.B, self.u) - np.dot(self.A[1:], self.y[: self.A.size - 1]))
        self.y = [y, *self.y[:-1]]
        return PlantSample(y=y, u_applied=u)


SETPOINTS = [(0, 0.0), *((40 + 40 * i, float((i + 1) % 2)) for i in range(11))]


def _run(
    target_s: float,
    *,
    n2: int = 5,
    A: np.ndarray = A_A,
    B: np.ndarray = B_A,
    n_samples: int = 480,
) -> Supervisor:
    cc = preset('oh', na=A.size - 1, nb=B.size - 1, n2=n2, sample_time_s=1.0)
    cfg = SupervisorConfig(
        rise_time_target_s=target_s,
        regulatory_objective='none',
        start_sample=0,
        servo_window=30,
        monitor=False,
        n2_bounds=(1, 50),
    )
    sup = Supervisor(cfg, cc)
    plant = ExactPlant(A, B)
    ClosedLoop(plant, GPCController(cc), model=(A, B), supervisor=sup).run(
        Schedule(n_samples=n_samples, setpoints=SETPOINTS)
    )
    return sup


def _n2s(sup: Supervisor) -> list[int]:
    return [int(str(d.changes['n2'])) for d in sup.decisions if 'n2' in d.changes]


def test_oh_range_on_process_a() -> None:
    span = reach.oh_range(A_A, B_A, preset('oh', na=1, nb=0), (1, 50), 1.0)
    assert span is not None
    # fastest: N2 = 1 is deadbeat (τ63 within the first sample); slowest at the clamp N2 = 50,
    # 8.7 s, on its way to the mean-level (open-loop) 10 s: 9.4 s at N2 = 100, 9.8 s at 500
    assert span.fast_rise_s < 1.0
    at_clamp = reach.oh_rise_time_samples(A_A, B_A, preset('oh', na=1, nb=0), 50)
    assert span.slowest_rise_s == pytest.approx(at_clamp, rel=1e-12)
    assert (
        8.0
        < span.slowest_rise_s
        < reach.oh_rise_time_samples(A_A, B_A, preset('oh', na=1, nb=0), 500)
        < 10.0
    )
    assert span.slow_knob == 50  # the slowest within the clamp: held there


def test_target_slower_than_mean_level_is_reported_and_the_knob_held() -> None:
    """A target 2.9x the slowest OH (and inside the 30-sample window, which could not
    measure a slower one): one decision when the law's proposal reaches the slow end, N2
    held there (the clamp here) from then on."""
    span = reach.oh_range(A_A, B_A, preset('oh', na=1, nb=0), (1, 50), 1.0)
    assert span is not None
    sup = _run(25.0)
    out = [d for d in sup.decisions if d.reason.startswith('target out of reach')]
    assert out, [d.reason for d in sup.decisions]
    assert '25 s >' in out[0].reason and 'slowest OH' in out[0].reason
    n2s = _n2s(sup)
    assert max(n2s) == span.slow_knob
    # held from the first out-of-reach decision on (11 setpoint steps, one decision)
    first = sup.decisions.index(out[0])
    assert all(n == span.slow_knob for n in _n2s_after(sup, first))
    assert len(out) == 1


def _n2s_after(sup: Supervisor, index: int) -> list[int]:
    return [int(str(d.changes['n2'])) for d in sup.decisions[index:] if 'n2' in d.changes]


def test_reachable_target_is_left_to_the_adjustment_law() -> None:
    sup = _run(6.0)
    assert not [d for d in sup.decisions if 'out of reach' in d.reason]
    last = sup.servo_measurements[-1]
    assert last.rise_time_s == pytest.approx(6.0, rel=0.2)


def test_target_faster_than_the_fastest_is_held_at_the_floor() -> None:
    # dead time 2 (B = [0, 0, b]): N2 >= 3; a 0.5 s target is beyond the fastest response
    A, B = np.array([1.0, -0.9048]), np.array([0.0, 0.0, 0.0952])
    sup = _run(0.5, n2=10, A=A, B=B)
    out = [d for d in sup.decisions if d.reason.startswith('target out of reach')]
    assert out and '< ' in out[0].reason and 'fastest OH' in out[0].reason
    assert min(_n2s(sup)) == 3


@pytest.mark.parametrize(
    ('B', 'floor'),
    [
        (np.array([0.0, 0.0, 0.0, 0.0952]), 4),  # dead time 3: N2 >= 4
        (np.array([-0.2, 0.1, 0.1952]), None),  # inverse response: N_min of 4.2.6
    ],
)
def test_n2_never_below_n_min_nor_dead_time(B: np.ndarray, floor: int | None) -> None:
    expected = floor if floor is not None else minimum_horizon(A_A, B)
    assert expected is not None and expected >= 2
    # a target far below reach drives (10.2.2) toward N2 = 1 every step
    sup = _run(0.01, n2=12, B=B)
    n2s = _n2s(sup)
    assert n2s and min(n2s) >= expected
    if floor is not None:  # monotonic: the fastest N2 is the floor itself
        assert min(n2s) == floor
    else:  # the inverse response is fastest above N_min (N2 = 14 here); held there
        span = Supervisor.knob_range(sup)
        assert span is not None and min(n2s) == span.fast_knob >= expected
    assert reach.n2_floor(A_A, B, 1) == expected
