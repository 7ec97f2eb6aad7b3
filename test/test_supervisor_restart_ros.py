"""A controller restarted under the supervisor gets the supervisor's settings again (real DDS,
separate processes): it comes up with its configured parameters (``n2`` 10, ``active``
adaptive) while the supervisor still believes it detuned N2 and switched to the backup PI."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

pytest.importorskip('rclpy')

from ros_helpers import observer, paced, process_group, stop_all_cleanly, wait_until
from stack_ros import MODULES, StackRecording, start_stack, wait_finished
from test_supervisor_backup import ROHRS
from test_supervisor_backup_ros import _Topics

from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import build_stack, run_in_process


def test_a_restarted_controller_gets_the_supervisors_settings_again(
    ros_domain_id: int, tmp_path: Path
) -> None:
    """Rohrs' process F: the supervisor detunes N2 to 20 and switches to the backup PI (as in
    test_supervisor_backup_ros). The controller is killed after that and started again; the
    supervisor sets n2 = 20 and active = backup again at the first sample the new controller
    answers, so from the next sample on the controller is on the backup PI again, and it says
    so on ``supervisor/decision``."""
    params = load_params_file(ROHRS)
    ts = build_stack(params).sample_time_s
    samples, kill_at = 170, 110
    params['scenario']['duration_s'] = samples * ts
    ref = build_stack(params)
    run_in_process(ref)
    assert ref.supervisor is not None
    before = [(d.sample, dict(d.changes)) for d in ref.supervisor.decisions if d.changes]
    assert before == [(51, {'n2': 20}), (81, {'active': 'backup'})]  # all before the kill
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = StackRecording(obs, model=False)
        topics = _Topics(obs)
        # The plant waits up to 5 s for a sample's u and acks (start_stack's timeout): long
        # enough for the supervisor to discover the new controller's parameter services
        # before the plant goes on without its ack.
        extra = {
            'lockstep.credit_topic': 'recorder/written',
            'lockstep.max_ahead': 1,
        }
        observed = {'supervisor/decision': 'supervisor', 'controller/supervised': 'controller'}
        with paced(obs, 'recorder/written', kill_at, group) as grant:
            start_stack(group, params, tmp_path, plant_extra=extra, observed=observed)
            wait_until(lambda: len(topics.reports) >= kill_at, 60.0, 'the samples before the kill')
            controller = next(p for p in group.processes if p.name == 'controller')
            os.kill(controller.pid, signal.SIGKILL)
            controller.popen.wait(timeout=5)
            controller.killed = True
            with topics.lock:
                n_reports = len(topics.reports)
                changes_before = list(topics.changes)
            n_before = len(rec.values['u'])
            grant[0] = samples
            wait_until(lambda: len(rec.warnings()) >= 1, 20.0, 'the plant to hold u')
            args = ['--ros-args', '--params-file', str(tmp_path / 'run_params.yaml')]
            group.start_module('controller2', MODULES['controller'], *args)
            stats = wait_finished(rec, n_before + 1, group, 90.0)
        stop_all_cleanly(group)
    assert int(stats['samples']) == samples
    assert changes_before == [('n2', 20), ('active', 'backup')]
    # the restarted controller's parameter changes: both settings, set again once
    assert sorted(topics.changes[len(changes_before) :]) == [('active', 'backup'), ('n2', 20)]
    reasserted = [d for d in topics.decisions if ' reassert: ' in d]
    assert len(reasserted) == 1, topics.decisions
    assert "'n2': 20" in reasserted[0] and "'active': 'backup'" in reasserted[0]
    # the new controller's reports: its first sample on the adaptive law (its configuration),
    # every later one on the backup PI
    flags = [r['backup'][0] for r in topics.reports[n_reports:]]
    assert len(flags) >= samples - kill_at - 10
    assert flags[0] == 0.0
    assert flags[1:] == [1.0] * (len(flags) - 1)
