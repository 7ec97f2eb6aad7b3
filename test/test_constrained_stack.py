"""Constrained GPC in the loop (issue 17): the ``constraints.*`` parameters, in-process runs with
the estimator updating every sample, the supervisor's knobs and the backup PI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gpc_ros.scenario.layouts import DIAGNOSTICS_LABELS, controller_diagnostics
from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import build_controller, build_stack, run_in_process

PARAMS = Path(__file__).resolve().parents[1] / 'params'


def _demo(duration_samples: int = 150, **constraints: float) -> dict[str, dict[str, object]]:
    params = load_params_file(PARAMS / 'demo_stirred_tank.yaml')
    params['scenario']['duration_s'] = duration_samples * 8.0
    for name, value in constraints.items():
        params['controller'][f'constraints.{name}'] = value
    return params


def test_constraints_are_parameters_with_descriptions_and_ranges() -> None:
    from gpc_ros.control.gpc import GPCConfig
    from gpc_ros.core.settings import field_specs

    specs, _ = field_specs(GPCConfig())
    names = {'u_min', 'u_max', 'du_max', 'y_min', 'y_max', 'slack_weight'}
    for name in names:
        spec = specs[f'constraints.{name}']
        assert spec.kind == 'float' and spec.metadata.get('doc')
    assert specs['constraints.slack_weight'].metadata['range'] == (1e-6, 1e12)


def test_self_tuning_run_meets_the_limits_and_reports_active_counts() -> None:
    """The stirred tank demo (estimator every sample, supervisor retuning N2) with limits."""
    params = _demo(u_min=0.0, u_max=70.0, du_max=4.0)
    stack = build_stack(params)
    rec = run_in_process(stack)
    u = np.concatenate([[rec.u_applied[0]], rec.u])
    # after the open-loop start-up (its levels are set, not planned)
    auto = slice(int(str(params['controller']['startup.n_samples'])), None)
    assert np.all(rec.u[auto] >= 0.0) and np.all(rec.u[auto] <= 70.0)
    assert np.all(np.abs(np.diff(u)[auto]) <= 4.0 + 1e-9)
    counts = np.array(rec.diagnostics['constraints_active'])
    assert counts.size == rec.u.size
    assert np.nanmax(counts[auto]) >= 1  # the rate limit bites on the setpoint steps
    assert np.any(counts[auto] == 0)
    assert rec.tuning, 'the supervisor retuned the controller during the run'
    diag = controller_diagnostics(stack.controller, None, manual=False)
    assert diag[DIAGNOSTICS_LABELS.index('qp_fallback')] == 0.0
    assert np.isfinite(diag[DIAGNOSTICS_LABELS.index('constraints_active')])


def test_unset_constraints_record_no_counts_and_far_limits_change_nothing() -> None:
    base = run_in_process(build_stack(_demo()))
    assert not base.diagnostics and 'constraints_active' not in base.signals
    far = run_in_process(build_stack(_demo(u_min=-1e6, u_max=1e6)))
    np.testing.assert_allclose(far.u, base.u, rtol=0, atol=1e-10)


def test_constraints_set_at_run_time() -> None:
    params = _demo()
    params['scenario']['events'] = ['400.0 controller constraints.du_max 2.0']
    rec = run_in_process(build_stack(params))
    u = np.concatenate([[rec.u_applied[0]], rec.u])
    start = 50  # the event's sample
    assert np.all(np.abs(np.diff(u)[start:]) <= 2.0 + 1e-9)
    assert np.max(np.abs(np.diff(u)[20:start])) > 2.0  # not limited before it
    counts = rec.diagnostics['constraints_active']
    assert len(counts) == rec.u.size and max(counts[start:]) >= 1


@pytest.mark.parametrize(
    ('values', 'name'),
    [
        ({'constraints.u_min': 80.0, 'constraints.u_max': 20.0}, 'constraints.u_min'),
        ({'constraints.du_max': -1.0}, 'constraints.du_max'),
        ({'constraints.slack_weight': 0.0}, 'constraints.slack_weight'),
    ],
)
def test_bad_constraints_name_the_parameter(values: dict[str, float], name: str) -> None:
    params = load_params_file(PARAMS / 'demo_stirred_tank.yaml')
    params['controller'].update(values)
    with pytest.raises(ValueError, match=name.replace('.', r'\.')):
        build_controller(params['controller'])


def test_backup_pi_and_constrained_gpc_share_the_loop() -> None:
    """Rohrs' loop with the backup PI: the constrained GPC tracks the PI's applied output."""
    params = load_params_file(PARAMS / 'supervisor_backup_rohrs.yaml')
    # +-5 leaves room for the unmodelled dynamics to grow, so the monitor switches to the backup
    # (at +-2 or +-3 the limits bound the oscillation, y within 1.2, and no switch is needed)
    params['controller'].update({'constraints.u_min': -5.0, 'constraints.u_max': 5.0})
    stack = build_stack(params)
    rec = run_in_process(stack)
    assert np.all(np.isfinite(rec.u))
    counts = np.array(rec.diagnostics['constraints_active'])
    assert np.any(np.isnan(counts)), 'the backup PI was active for a while (no count then)'
    assert np.nanmax(counts) >= 1
