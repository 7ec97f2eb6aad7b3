"""Lock-step protocol over real DDS: a two-process echo loop equals the in-process loop; the
whole stack with the supervisor off the plant's critical path equals the in-process run."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from ros_helpers import Recording, observer, observer_credit, process_group, wait_until
from stack_ros import MODULES, StackRecording, wait_finished, write_params
from std_msgs.msg import Float64, UInt64

from gpc_ros.nodes.echo_demo import (
    EchoController,
    EchoControllerConfig,
    EchoPlant,
    EchoPlantConfig,
    simulate,
)
from gpc_ros.nodes.qos import lockstep_qos
from gpc_ros.scenario.handshake import handshake_parameters
from gpc_ros.scenario.params_files import NODE_NAMES, load_params_file
from gpc_ros.scenario.stack import build_stack, run_in_process

ECHO = 'gpc_ros.nodes.echo_demo'


def _plant_args(samples: int, *extra: str) -> list[str]:
    return [
        'plant',
        '--ros-args',
        '-p',
        f'lockstep.max_samples:={samples}',
        '-p',
        'lockstep.timeout_s:=2.0',
        *extra,
    ]


def test_two_process_echo_loop_equals_in_process_loop(ros_domain_id: int, tmp_path: Path) -> None:
    samples = 2000
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = Recording(obs, ('y', 'u'))
        group.start_module('controller', ECHO, 'controller', '--ros-args', '-p', 'setpoint:=2.0')
        # The observer's reader of u matched to the controller's writer before the plant starts:
        # the plant counts the observer's reader of u in the graph only, and a writer that has
        # not matched a reader yet does not send it u(0).
        u_sub = rec.subscriptions['u']
        wait_until(lambda: u_sub.get_publisher_count() > 0, 30.0, "the controller's u")
        # The observer paces the plant (at most 500 samples ahead of what it holds): a loaded
        # machine slowed it below the plant's 3000 samples/s, and the writers' keep-last
        # history of 1000 dropped what it had not received yet (1739 of 2000 arrived).
        with observer_credit(obs, rec):
            group.start_module(
                'plant',
                ECHO,
                *_plant_args(
                    samples,
                    '-p',
                    'lockstep.wait_for_nodes:=[echo_controller, test_observer]',
                    '-p',
                    "lockstep.wait_for_subscribers:=['y:2', 'u:2']",
                    '-p',
                    'lockstep.credit_topic:=test/credit',
                    '-p',
                    'lockstep.max_ahead:=500',
                ),
            )
            wait_until(lambda: rec.finished() is not None, 40.0, 'the plant to finish')
            try:
                wait_until(lambda: len(rec.values['u']) >= samples, 30.0, 'the last u')
            except BaseException:  # which side lost what
                print(f'received: y {len(rec.values["y"])}, u {len(rec.values["u"])}')
                print(group.outputs())
                raise
        stats = rec.finished()
        assert stats is not None
        print(f'\nlock-step echo loop: {float(stats["samples_per_s"]):.0f} samples/s')
        assert stats['timeouts'] == '0', group.outputs()
    ys, us = simulate(samples, EchoPlantConfig(), EchoControllerConfig(setpoint=2.0))
    # Samples 0 .. samples - 1, each once: not the sample after the last step.
    assert len(rec.values['y']) == len(rec.values['u']) == samples
    assert rec.values['y'] == pytest.approx(ys[:samples], abs=1e-12, rel=0)
    assert rec.values['u'] == pytest.approx(us, abs=1e-12, rel=0)


def test_timeout_holds_last_u_and_reports(ros_domain_id: int, tmp_path: Path) -> None:
    answered, samples = 5, 8
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = Recording(obs, ('y',))
        u_pub = obs.node.create_publisher(Float64, 'u', lockstep_qos())
        count = [0]

        def answer(msg: Float64) -> None:  # a controller that stops after `answered` samples
            if count[0] < answered:
                u_pub.publish(Float64(data=1.0 - msg.data))
            count[0] += 1

        obs.node.create_subscription(Float64, 'y', answer, lockstep_qos())
        group.start_module(
            'plant',
            ECHO,
            'plant',
            '--ros-args',
            '-p',
            f'lockstep.max_samples:={samples}',
            '-p',
            'lockstep.timeout_s:=0.1',
            '-p',
            "lockstep.wait_for_subscribers:=['y:1']",
        )
        wait_until(lambda: rec.finished() is not None, 20.0, 'the plant to finish')
        stats = rec.finished()
        assert stats is not None
        assert stats['timeouts'] == str(samples - answered)
        assert len(rec.warnings()) == samples - answered
    ys, us = simulate(answered, EchoPlantConfig(), EchoControllerConfig())
    y = ys[-1]
    for _ in range(samples - answered):  # u(answered - 1) is held
        y = 0.9 * y + 0.1 * us[-1]
        ys.append(y)
    assert rec.values['y'] == pytest.approx(ys[:samples], abs=1e-12, rel=0)


def test_realtime_mode_runs_on_the_wall_clock(ros_domain_id: int, tmp_path: Path) -> None:
    samples = 25
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = Recording(obs, ('y', 'u'))
        group.start_module('controller', ECHO, 'controller')
        group.start_module(
            'plant',
            ECHO,
            *_plant_args(
                samples,
                '-p',
                'lockstep.mode:=realtime',
                '-p',
                'lockstep.sample_time_s:=0.04',
                '-p',
                "lockstep.wait_for_subscribers:=['y:2']",
            ),
        )
        wait_until(lambda: rec.finished() is not None, 20.0, 'the plant to finish')
        stats = rec.finished()
        assert stats is not None
        rate = float(stats['samples_per_s'])
        assert 10.0 < rate < 40.0  # 25 samples/s nominal; the tolerance is for a loaded machine
        warnings = [{kv.key: kv.value for kv in s.values} for s in rec.warnings()]
    assert len(rec.values['y']) == samples
    # Every sample compared, on a loaded machine too: the plant steps sample t with u(t) when
    # it came within its 40 ms, and holds the u it applied last when it reports u(t) missing
    # (held from 0.0 at sample 0). With no late sample this is the lock-step loop.
    late = {int(w['sample']) for w in warnings if 'u' in w.get('missing', '').split(',')}
    assert len(late) == int(stats['timeouts']), (late, stats)
    plant, controller = EchoPlant(EchoPlantConfig()), EchoController(EchoControllerConfig())
    expected, applied = [plant.y], 0.0
    for t in range(samples - 1):
        if t not in late:
            applied = controller.step(expected[-1])  # u(t) from y(t)
        expected.append(plant.step(applied))
    print(f'\nrealtime echo loop: {len(late)} late samples {sorted(late)}')
    assert rec.values['y'] == pytest.approx(expected, abs=1e-12, rel=0)
    if not late:
        ys, _ = simulate(samples, EchoPlantConfig(), EchoControllerConfig())
        assert expected == pytest.approx(ys[:samples], abs=1e-12, rel=0)


def test_the_end_waits_for_the_recorders_credit(ros_domain_id: int, tmp_path: Path) -> None:
    """The final report comes only once the credit topic covers the last sample."""
    samples = 20
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = Recording(obs, ('y', 'u'))
        credit = obs.node.create_publisher(UInt64, 'written', lockstep_qos())
        group.start_module('controller', ECHO, 'controller')
        group.start_module(
            'plant',
            ECHO,
            *_plant_args(
                samples,
                '-p',
                'lockstep.wait_for_nodes:=[echo_controller, test_observer]',
                '-p',
                "lockstep.wait_for_subscribers:=['y:2', 'u:2']",
                '-p',
                'lockstep.credit_topic:=written',
                '-p',
                'lockstep.max_ahead:=50',
            ),
        )
        wait_until(lambda: len(rec.values['y']) >= samples, 40.0, 'the last sample')
        for granted in (samples // 2, samples - 2):  # behind the last sample: no end yet
            credit.publish(UInt64(data=granted))
            time.sleep(0.5)
            assert rec.finished() is None
        credit.publish(UInt64(data=samples - 1))  # the last sample is samples - 1
        wait_until(lambda: rec.finished() is not None, 5.0, 'the final report')
        assert len(rec.values['y']) == samples  # nothing was published past the end
        assert not rec.warnings()


PARAMS = Path(__file__).resolve().parents[1] / 'params'
SUPERVISOR_OFF_THE_PATH: dict[str, dict[str, object]] = {
    # The plant waits for u(t) and the scenario's ack only: estimator/done is implied by u(t)
    # (the controller waits for model(t)); the supervisor's ack of t-1 gates u(t) instead.
    # Sample 0 still waits until the estimator and the supervisor are ready (their ack
    # writers exist): a node not ready at sample 0 would skip it.
    'plant': {
        'lockstep.ack_topics': ['scenario/done'],
        'lockstep.wait_for_publishers': ['estimator/done', 'supervisor/done'],
    },
    'controller': {'timing.previous_acks': ['supervisor/done']},
}


def test_supervisor_ack_to_the_controller_equals_in_process(
    ros_domain_id: int, tmp_path: Path
) -> None:
    """The shorter chain (``timing.previous_acks``, benchmarks/bench_stack.py's proposed
    handshake): u(t) waits for the supervisor's ack of t-1, the plant no longer for the
    supervisor or the estimator; the supervisor's retunes (n2 at samples 70 and 145) still apply
    from the next sample, so the run equals the in-process one sample for sample."""
    samples = 160
    params = load_params_file(PARAMS / 'demo_stirred_tank.yaml')
    params['scenario']['duration_s'] = samples * build_stack(params).sample_time_s
    stack = build_stack(params)
    full = {name: dict(values) for name, values in params.items()}
    for node, values in handshake_parameters(stack, observers=1).items():
        full.setdefault(node, {}).update(values)
    for node, values in SUPERVISOR_OFF_THE_PATH.items():
        full[node].update(values)
    full['plant']['lockstep.timeout_s'] = 5.0
    path = write_params(full, tmp_path / 'run_params.yaml')
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = StackRecording(obs, model=True)
        for name in NODE_NAMES:
            group.start_module(name, MODULES[name], '--ros-args', '--params-file', str(path))
        stats = wait_finished(rec, samples, group, 90.0)
        print(f'\nsupervisor off the path: {float(stats["samples_per_s"]):.0f} samples/s')
        assert stats['timeouts'] == '0', group.outputs()
    reference = build_stack(params)
    ref = run_in_process(reference)
    assert reference.supervisor is not None
    retunes = [d.sample for d in reference.supervisor.decisions if 'n2' in d.changes]
    assert len(retunes) >= 2, reference.supervisor.decisions  # retunes inside the run
    assert len(rec.values['y']) == samples
    np.testing.assert_allclose(rec.values['y'], ref.y, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rec.values['u'], ref.u, rtol=0, atol=1e-9)
    # u_applied of sample t is what the plant applied at t - 1.
    np.testing.assert_allclose(rec.values['u_applied'][1:], ref.u_applied[:-1], atol=1e-9)
    theta = [(*a, *b) for a, b in rec.values['model'][:samples]]
    ref_theta = [(*A[1:], *B) for A, B in ref.theta]
    np.testing.assert_allclose(np.array(theta), np.array(ref_theta), rtol=0, atol=1e-9)
