"""The operations supervisor's backup PI as the node stack builds it (ROS-free).

The same objects run in the controller and supervisor nodes (test_supervisor_backup_ros.py
compares the processes with these runs sample for sample).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gpc_ros.control.gpc import GPCConfig, GPCController
from gpc_ros.core.settings import field_specs, poly_to_text
from gpc_ros.scenario.handshake import handshake_parameters
from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import build_stack, run_in_process
from gpc_ros.sim.simulator import ClosedLoop
from gpc_ros.supervision.backup import (
    BackupSettings,
    ModelReport,
    apply_report,
    report_parts,
    supervised_controller,
)
from gpc_ros.supervision.supervised import SupervisedController, adaptive_config
from gpc_ros.supervision.supervisor import Supervisor
from plant_sim.linear import table_5_1_model

PARAMS = Path(__file__).resolve().parents[1] / 'params'
ROHRS = PARAMS / 'supervisor_backup_rohrs.yaml'


def rohrs_params() -> dict[str, dict[str, object]]:
    return load_params_file(ROHRS)


def test_the_params_file_builds_the_supervised_controller_linked_to_the_supervisor() -> None:
    stack = build_stack(rohrs_params())
    ctrl = stack.controller
    assert isinstance(ctrl, SupervisedController)
    assert ctrl.supervisor is stack.supervisor
    assert stack.supervisor is not None and stack.supervisor.config.backup
    assert ctrl.config.active == 'adaptive' and ctrl.config.n2 == 10
    pid = ctrl.backup.config
    assert (pid.K_c, pid.tau_i_s, pid.form, pid.sample_time_s) == (0.2, 1.0, 'i_on_sp', 0.1)
    assert ctrl.start_from == 'mean'
    specs, _ = field_specs(ctrl.config)
    assert specs['active'].kind == 'str' and not specs['active'].metadata.get('read_only')
    # the controller waits for the supervisor's reader of its model report
    shake = handshake_parameters(stack)['controller']['handshake.subscribers']
    assert 'controller/supervised:1' in shake  # type: ignore[operator]


def test_rohrs_caught_before_the_band_and_the_backup_keeps_it_bounded() -> None:
    """Rohrs' process F, reduced model, C_c = 1, N2 = 10 (unstable, 5.19), N2 bounded at 20.

    Band: the instability is detected before |w - y| has exceeded the setpoint step of 1
    (measured: at 5.1 s, 3.1 s after the step, |w - y| <= 1.0 up to then); from the switch on
    |w - y| stays within 1.5 (measured 1.02) and the last 10 s are within 0.01 of the setpoint
    (measured 6.5e-6). Without the supervisor the loop passes |y| = 100.
    """
    stack = build_stack(rohrs_params())
    rec = run_in_process(stack)
    sup, ctrl = stack.supervisor, stack.controller
    assert sup is not None
    kinds = [d.kind for d in sup.decisions]
    assert kinds[:3] == ['instability', 'detune', 'backup']
    assert sup.decisions[1].changes == {'n2': 20}
    assert sup.decisions[2].changes == {'active': 'backup'}
    assert all(d.reason for d in sup.decisions)
    first = sup.decisions[0].sample
    e = np.abs(rec.w - rec.y)
    assert e[: first + 1].max() <= 1.0 + 1e-9
    assert 'return' in kinds and sup.state.returns == 1
    assert [a for _, a in ctrl.switches] == ['backup', 'adaptive', 'backup']
    switch = ctrl.switches[0][0]
    assert e[switch:].max() <= 1.5
    assert e[-100:].max() < 0.01
    # the applied tuning record: what the loop applied, sample by sample
    applied = [(t['sample'], t.get('active')) for t in rec.tuning if 'active' in t]
    assert applied == ctrl.switches

    params = rohrs_params()
    params['supervisor']['enabled'] = False
    free = run_in_process(build_stack(params))
    assert np.abs(free.y).max() > 100.0


def test_the_return_to_adaptive_control_is_bumpless() -> None:
    """At the return the adaptive controller restarts at the mean output, which the PI's
    settled output equals: u moves by less than 0.02 (measured 0.006)."""
    stack = build_stack(rohrs_params())
    rec = run_in_process(stack)
    back = next(t for t, a in stack.controller.switches if a == 'adaptive')
    assert abs(rec.u[back] - rec.u[back - 1]) < 0.02


def test_a_switch_and_a_return_by_events_are_bumpless_with_start_from_current() -> None:
    """Operator switches (the scenario sets ``active``): to the PI during the setpoint
    transient, back at steady state. The PI's first move is its own velocity-form increment
    from the applied u, ``Δu(t) = K_c[(1 + T_s/τ_I) e(t) - e(t-1)]`` (2.4.1), not a jump to its
    positional output; at the return GPC resumes from the applied u, not from its own last u."""
    params = _stable_params(start_from='current')
    rec = run_in_process(build_stack(params))
    e = rec.w - rec.y
    k_c, a = 1.0, 1.0 / 8.0
    t = 6  # one sample after the setpoint step
    assert rec.u[t] - rec.u[t - 1] == pytest.approx(k_c * ((1 + a) * e[t] - e[t - 1]), abs=1e-12)
    params['scenario']['events'] = []
    without = run_in_process(build_stack(params))
    np.testing.assert_array_equal(without.u[:t], rec.u[:t])
    assert abs(without.u[t] - rec.u[t]) > 1e-3  # the PI acts from that very sample
    # the return, on the PI loop still settling: GPC's own first increment from the applied
    # u (a jump back to its own last output, u(5) = 1.9, would be 0.9)
    assert abs(rec.u[120] - rec.u[119]) < 1e-3
    assert abs(rec.u[t - 1] - rec.u[119]) > 0.5
    assert np.abs(rec.w - rec.y)[-20:].max() < 1e-3


def _stable_params(*, start_from: str) -> dict[str, dict[str, object]]:
    """Process B (second order, Ts = 1) under GPC OH on its exact model and a backup PI."""
    A, B = table_5_1_model('B')
    return {
        '/**': {'sample_time_s': 1.0},
        'plant': {'plant': 'B'},
        'controller': {
            'controller_type': 'gpc',
            'model_A': poly_to_text(A),
            'model_B': poly_to_text(B),
            'n2': 10,
            'backup.enabled': True,
            'backup.K_c': 1.0,
            'backup.tau_i_s': 8.0,
            'backup.start_from': start_from,
        },
        'scenario': {
            'duration_s': 200.0,
            'setpoint_times_s': [0.0, 5.0],
            'setpoint_values': [0.0, 1.0],
            'events': ['6.0 controller active backup', '120.0 controller active adaptive'],
        },
    }


def test_the_node_path_of_the_model_report_gives_the_same_decisions() -> None:
    """What the two nodes do: the controller's supervised controller reports to a
    :class:`ModelReport`, the message parts reach a separate supervisor through
    :func:`apply_report` before its ``observe``; same decisions as the linked in-process run."""
    linked = build_stack(rohrs_params())
    ref = run_in_process(linked)
    assert linked.supervisor is not None
    stack = build_stack(rohrs_params())
    assert stack.supervisor is not None
    sup: Supervisor = stack.supervisor  # typed: the narrowing does not reach the class below
    ctrl = stack.controller
    report = ModelReport()
    ctrl.supervisor = report

    class Remote:
        """The supervisor node: it reads the report of the sample, then observes."""

        config = sup.config

        def observe(self, w: float, y: float, u: float) -> object:
            parts = dict(report_parts(report, ctrl.active))
            assert apply_report(sup, parts)
            return sup.observe(w, y, u)

        def retune(self, config: object) -> None:  # pragma: no cover - no supervisor events
            raise AssertionError

    first = stack.plant.reset()
    ctrl.reset(first.u_applied, first.y)
    rec = ClosedLoop(
        stack.plant,
        ctrl,
        model=stack.model,
        supervisor=Remote(),  # type: ignore[arg-type]  # a stand-in: ClosedLoop takes a Supervisor
    ).run(stack.schedule)
    np.testing.assert_array_equal(rec.u, ref.u)
    assert sup.decisions == linked.supervisor.decisions


def test_apply_report_skips_a_report_without_a_model() -> None:
    report = ModelReport()
    parts = dict(report_parts(report, 'adaptive'))
    assert parts == {'a': [], 'b': [], 'design_stable': [1.0], 'backup': [0.0]}
    linked = build_stack(rohrs_params()).supervisor
    assert linked is not None
    sup = Supervisor(linked.config, GPCConfig())
    assert not apply_report(sup, parts)
    report.observe_model(np.array([1.0, -0.9]), np.array([0.1]), design_stable=False)
    parts = dict(report_parts(report, 'backup'))
    assert parts == {'a': [-0.9], 'b': [0.1], 'design_stable': [0.0], 'backup': [1.0]}
    assert apply_report(sup, parts)
    assert not apply_report(sup, {'b': [0.1], 'design_stable': [math.nan]})


def test_supervised_controller_builder_and_configs() -> None:
    settings = BackupSettings(enabled=True, K_c=0.5, tau_i_s=5.0)
    base = GPCConfig(n2=12, sample_time_s=2.0)
    ctrl = supervised_controller(GPCController, base, settings)
    assert isinstance(ctrl, SupervisedController)
    assert ctrl.backup.config.sample_time_s == 2.0
    assert ctrl.backup.config.limits == base.limits
    assert adaptive_config(ctrl.config) == base
    assert type(supervised_controller(GPCController, base, BackupSettings())) is GPCController
    started = supervised_controller(
        GPCController, ctrl.config.__class__(**{**vars(base), 'active': 'backup'}), settings
    )
    assert started.active == 'backup'


@pytest.mark.parametrize(
    ('section', 'name', 'value', 'match'),
    [
        ('controller', 'backup.K_c', 0.0, 'backup.K_c'),
        ('controller', 'backup.tau_i_s', -1.0, 'backup.tau_i_s'),
        ('controller', 'backup.form', 'pd', 'backup.form'),
        ('controller', 'backup.start_from', 'zero', 'backup.start_from'),
        ('controller', 'backup.mean_forgetting', 1.0, 'backup.mean_forgetting'),
        ('controller', 'backup.enabled', False, 'backup: true needs the backup PI'),
        ('controller', 'controller_type', 'pid', 'backup.enabled'),
        ('controller', 'active', 'manual', 'active'),
    ],
)
def test_bad_backup_settings_name_the_parameter(
    section: str, name: str, value: object, match: str
) -> None:
    params = rohrs_params()
    params[section][name] = value
    if name == 'controller_type':
        params['controller'].update({'K_c': 1.0, 'tau_i_s': 1.0})
        for key in ('n1', 'n2', 'nu', 'lam', 'C_c', 'model_A', 'model_B'):
            params['controller'].pop(key)
    with pytest.raises(ValueError, match=match):
        build_stack(params)
