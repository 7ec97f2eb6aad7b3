"""Measurement faults in-process: NaN, inf, absurd values, spikes, a frozen sensor and
out-of-range thermocouple readings on the stirred tank heater under self-tuning GPC with the
performance supervisor (the demo scenario).

The faults are scenario events on the plant's ``fault.*`` parameters and the screen is its
``screen.*`` parameters, exactly as a params file gives them to the plant node: ``build_stack``
puts both into the plant's :class:`gpc_ros.supervision.screen.MeasurementChain`, the one the node
runs.
Each test asserts what the loop does at the faulted samples: the controller holds u, the
estimator does not move theta and reports the update as not accepted, the supervisor does not
retune, and the rejection is recorded (``y_rejected``, the chain's events with their reasons).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest

from gpc_ros.core.settings import current_values
from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.plant import LivePlant
from gpc_ros.scenario.stack import StackLoop, build_stack, run_in_process
from gpc_ros.sim.simulator import Record
from gpc_ros.supervision.measurement_screen import ScreenedPlant
from gpc_ros.supervision.screen import MeasurementConfig, ScreenConfig, SensorFault

PARAMS = Path(__file__).resolve().parents[1] / 'params'
SAMPLES = 260
TS = 8.0
SPAN = ScreenConfig(enabled=True, max_rate=6.0, frozen_samples=5, y_min=22.0, y_max=54.0)


def fault_events(faults: Mapping[int, SensorFault]) -> list[str]:
    """Scenario events that start each fault at its sample (the first corrupted reading):
    set one sample earlier, value and duration first, the mode last."""
    events = []
    for t, fault in sorted(faults.items()):
        at = (t - 1) * TS
        events += [
            f'{at} plant fault.value {fault.value!r}',
            f'{at} plant fault.samples {fault.samples}',
            f'{at} plant fault.mode {fault.mode}',
        ]
    return events


def fault_params(
    faults: Mapping[int, SensorFault], screen: ScreenConfig | None
) -> dict[str, dict[str, object]]:
    """The demo scenario with ``faults`` as events and ``screen`` as plant parameters."""
    params = load_params_file(PARAMS / 'demo_stirred_tank.yaml')
    params['scenario']['duration_s'] = SAMPLES * TS
    params['scenario']['events'] = fault_events(faults)
    if screen is not None:
        values = current_values(MeasurementConfig(screen=screen))
        params['plant'].update({k: v for k, v in values.items() if k.startswith('screen.')})
    return params


def run(
    faults: Mapping[int, SensorFault], screen: ScreenConfig | None
) -> tuple[Record, LivePlant]:
    """The demo loop with ``faults`` injected, screened by ``screen`` (None: no screen)."""
    stack = build_stack(fault_params(faults, screen))
    return run_in_process(stack), stack.plant


@pytest.fixture(scope='module')
def baseline() -> Record:
    return run({}, SPAN)[0]


def _events(plant: LivePlant) -> list[tuple[int, str]]:
    """``(sample, reason)`` of every rejected reading."""
    return [(t, m.reason) for t, m in plant.events if not m.ok]


def _assert_held(rec: Record, samples: list[int]) -> None:
    """At every sample in ``samples``: u held, theta unchanged and not accepted, no retune."""
    theta = [(*a, *b) for a, b in rec.theta]
    tuned = {entry['sample'] for entry in rec.tuning}
    for t in samples:
        assert rec.u[t] == rec.u[t - 1], f'u moved at rejected sample {t}'
        assert theta[t] == theta[t - 1], f'theta moved at rejected sample {t}'
        assert not rec.accepted[t], f'estimate at rejected sample {t} reported accepted'
        assert t + 1 not in tuned, f'supervisor retuned on the rejected sample {t}'


def _finite_and_bounded(rec: Record) -> None:
    assert np.all(np.isfinite(rec.u)) and np.all((rec.u >= 0.0) & (rec.u <= 100.0))
    assert np.all(np.isfinite(np.array([(*a, *b) for a, b in rec.theta])))


def _rejected(rec: Record) -> list[int]:
    """The samples whose reading was rejected (``rec.signals[k]`` comes with y(k + 1))."""
    return [int(t) + 1 for t in np.flatnonzero(np.array(rec.signals['y_rejected']) == 1.0)]


def test_no_fault_no_rejection(baseline: Record) -> None:
    """The screen settings reject nothing in a fault-free run (no false alarms)."""
    assert _rejected(baseline) == []
    assert np.all(np.isfinite(baseline.y))


CASES = {
    'nan': ({100: SensorFault(mode='nan', samples=2)}, [100, 101]),
    'inf': ({100: SensorFault(mode='inf', value=-1.0, samples=1)}, [100]),
    'absurd': ({100: SensorFault(mode='value', value=1e9, samples=3)}, [100, 101, 102]),
    'spike': ({100: SensorFault(mode='offset', value=15.0, samples=1)}, [100]),
    # a thermocouple reading pinned at the end of its span (the plant clips to 22-54 degC)
    'thermocouple_high': ({100: SensorFault(mode='value', value=54.0, samples=4)}, [100, 103]),
    'thermocouple_low': ({100: SensorFault(mode='value', value=-40.0, samples=2)}, [100, 101]),
    # frozen for 12 samples: the screen rejects from the 5th identical reading on
    'frozen': ({100: SensorFault(mode='frozen', samples=12)}, list(range(103, 112))),
}


@pytest.mark.parametrize('name', list(CASES))
def test_screened_fault(name: str, baseline: Record) -> None:
    faults, expected = CASES[name]
    rec, plant = run(faults, SPAN)
    rejected = _rejected(rec)
    for t in expected:
        assert t in rejected, f'{name}: sample {t} not rejected ({rejected})'
    # only readings from the faulted samples (and, for the velocity limit, the first good
    # reading after a long fault) are rejected; each has a recorded reason
    fault_end = max(f.samples for f in faults.values()) + min(faults)
    assert all(min(faults) <= t <= fault_end + 1 for t in rejected), rejected
    assert [t for t, _ in _events(plant)] == rejected
    assert all(reason for _, reason in _events(plant))
    faulty = [t for t, m in plant.events if m.faulty]
    first = min(faults)
    assert faulty == list(range(first, first + max(f.samples for f in faults.values())))
    _assert_held(rec, rejected)
    _finite_and_bounded(rec)
    np.testing.assert_array_equal(rec.u[:100], baseline.u[:100])  # identical up to the fault
    # the loop gets back on track: the last 60 samples track the setpoint like the baseline.
    # Measured: mean |y - w| 0.688-0.723 degC against the baseline's 0.725 (ratio 0.950-0.997
    # over the seven cases; the runs are deterministic). Bound: 5 % above the baseline.
    err = np.abs(rec.y[-60:] - rec.w[-60:]).mean()
    err_ref = np.abs(baseline.y[-60:] - baseline.w[-60:]).mean()
    assert err <= 1.05 * err_ref, (err, err_ref)


def test_unscreened_nonfinite_handled_by_the_blocks() -> None:
    """Without the screen a NaN or inf still reaches no state: the control law holds u and the
    estimator holds its inputs (the blocks' own guards)."""
    faults = {100: SensorFault(mode='nan', samples=1), 150: SensorFault(mode='inf', samples=1)}
    rec, _ = run(faults, None)
    assert math.isnan(rec.y[100]) and math.isinf(rec.y[150])
    _assert_held(rec, [100, 150])
    _finite_and_bounded(rec)


def test_unscreened_absurd_value_is_absorbed() -> None:
    """Why the screen exists: without it a finite absurd reading (1e6 degC) is acted on.

    Compared with the fault-free unscreened run at the same sample (u and theta move at every
    sample anyway). Measured: u(100) = 0 (u_min: the heater off) against 57.7 fault-free, where
    a sample moves u by 1.5 (median); theta(100) is off by 3.6e4 against a median step of 2e-3.
    The bounds keep a margin of 5x (u) and 36x (theta) below the measured deviation."""
    rec, _ = run({100: SensorFault(mode='value', value=1e6, samples=1)}, None)
    clean, _ = run({}, None)
    np.testing.assert_array_equal(rec.u[:100], clean.u[:100])  # the same run up to the fault
    assert rec.y[100] == 1e6  # unscreened: the reading reaches the blocks
    assert rec.u[100] == 0.0 and clean.u[100] > 10.0, (rec.u[100], clean.u[100])
    theta = np.array([(*a, *b) for a, b in rec.theta])
    theta_clean = np.array([(*a, *b) for a, b in clean.theta])
    np.testing.assert_array_equal(theta[:100], theta_clean[:100])
    assert np.max(np.abs(theta[100] - theta_clean[100])) > 1e3


def test_supervisor_screen_logs_decisions() -> None:
    """The operations supervisor's own screen (SupervisorConfig.max_rate/frozen_samples) records
    each transition as a 'measurement' decision, so the event is in its decision log."""
    params = fault_params({100: SensorFault(mode='offset', value=15.0)}, None)
    params['supervisor']['max_rate'] = 6.0
    stack = build_stack(params)
    assert stack.supervisor is not None
    plant = ScreenedPlant(stack.plant, stack.supervisor)  # the fault events reach stack.plant
    first = plant.reset()
    stack.controller.reset(first.u_applied, first.y)
    rec = StackLoop(
        plant,
        stack.controller,
        estimator=stack.estimator,
        supervisor=stack.supervisor,
        startup=stack.startup,
    ).run(stack.schedule)
    kinds = [(d.sample, d.kind) for d in stack.supervisor.decisions if d.kind == 'measurement']
    assert len(kinds) == 2, stack.supervisor.decisions  # rejected, then accepted again
    _assert_held(rec, [100])
