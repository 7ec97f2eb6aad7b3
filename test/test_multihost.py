"""The loop across machines (issue 8), on test hosts of the test's own (:mod:`netns_helpers`).

Host ``h1`` runs ``gpc-ros run --nodes plant,recorder``; host ``h2`` runs ``gpc-ros run --nodes
estimator,controller,supervisor,scenario`` with the same scenario and domain id. DDS crosses the
veth link between them by UDP only (static peers, no shared memory: see :mod:`netns_helpers`).

* Two loops at once on the same two hosts, in two domains: each reproduces its single-host
  in-process run (:func:`gpc_ros.scenario.stack.run_in_process`) sample for sample, so neither saw
  a
  message of the other; the first loop's controller side starts late (the plant waits for it).
* The link cut for a few seconds mid-run: the plant holds u, reports every held sample on
  ``/diagnostics`` (in the bag), and the loop runs to its end when the link is back.
* Real-time mode across the link until the plant's machine stops its part (Ctrl-C): the other
  side sees the plant leave without a final report and ends with a failure (exit 1).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

pytest.importorskip('rclpy', reason='rclpy (ROS 2 Jazzy wheels) is not installed')

from netns_helpers import (
    HostProcess,
    TestHost,
    TestNetwork,
    two_hosts,
    unavailable_reason,
)

from gpc_ros.bag.io import read_bag
from gpc_ros.nodes import launch_env, run_plan
from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import build_stack, run_in_process
from gpc_ros.sim.simulator import Record

ROOT = Path(__file__).resolve().parents[1]
PROCESS_A = ROOT / 'test' / 'data' / 'process_a_gpc.yaml'
DEMO = ROOT / 'params' / 'demo_stirred_tank.yaml'
GPC_ROS = [sys.executable, '-c', 'import sys; from gpc_ros.cli.main import main; sys.exit(main())']
PLANT_SIDE = 'plant,recorder'
CONTROL_SIDE = 'estimator,controller,supervisor,scenario'
NO_SUPERVISOR = 'estimator,controller,scenario'
RUN_TIMEOUT_S = 150.0
"""Generous: a wait, never a result (2 loaded cores)."""

SAMPLE_WATCH = """
import itertools
from gpc_ros.nodes.common import real_time_priority
real_time_priority()
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = Node('test_sample_watch')
count = itertools.count()
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
sub = node.create_subscription(
    Float64MultiArray, 'plant/signals', lambda m: print(next(count), flush=True), qos
)


def matched():
    if sub.get_publisher_count() > 0:
        print('matched', flush=True)
        timer.cancel()


timer = node.create_timer(0.05, matched)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
"""
"""An observer in h1 printing a count of the plant's samples (the test cuts the link mid-run).

It reads ``plant/signals``, which the plant's start-up handshake does not count: a reader of
``/clock`` or ``y`` would stand in for the recorder in ``lockstep.wait_for_subscribers``, and
the plant could start before the recorder has subscribed. It prints ``matched`` once it has
matched the plant's writer (:func:`start_watched_plant`): the plant does not wait for it, so a
watcher still in discovery would see no sample of a short run. It runs at the nodes' priority
(``GPC_ROS_RT_PRIORITY``, the wall-clock lane's): at the normal one beside two busy lanes it
had counted 26 samples when the real-time plant had run all 300, and the link was never cut."""


@pytest.fixture
def network(tmp_path: Path) -> Iterator[TestNetwork]:
    reason = unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    with two_hosts(tmp_path / 'net') as net:
        yield net


@pytest.fixture
def domains() -> tuple[int, int]:
    """Two domain ids of this helper's block (the hosts are private: no other test sees them)."""
    base = int(os.environ.get('GPC_TEST_DOMAIN_BASE', '20'))
    return base + 28, base + 29


def scenario(tmp_path: Path, source: Path, name: str, **changes: dict[str, Any]) -> Path:
    """A copy of ``source`` with ``changes[node]`` merged into its ``ros__parameters``."""
    doc = yaml.safe_load(source.read_text())
    for node, values in changes.items():
        doc.setdefault(node, {}).setdefault('ros__parameters', {}).update(values)
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


@dataclass(frozen=True)
class Loop:
    """One control loop: its scenario and domain (both sides of the link use the same)."""

    scenario_file: Path
    domain: int


def start_side(
    net: TestNetwork,
    host: TestHost,
    name: str,
    loop: Loop,
    *,
    nodes: str,
    out: Path | None = None,
    extra: Sequence[str] = (),
) -> HostProcess:
    """``gpc-ros run SCENARIO --nodes NODES --domain-id DOMAIN`` in ``host``."""
    command = [*GPC_ROS, 'run', str(loop.scenario_file), '--nodes', nodes, '--quiet']
    command += ['--domain-id', str(loop.domain)]
    if out is not None:
        command += ['--out', str(out)]
    command += extra
    return net.start(name, host, command, net.dds_env(host, loop.domain))


def start_watched_plant(
    net: TestNetwork, host: TestHost, loop: Loop, bag: Path, extra: Sequence[str] = ()
) -> tuple[HostProcess, HostProcess]:
    """The sample watcher and the plant side in ``host``; returns once the watcher has matched
    the plant's ``plant/signals`` writer (the plant waits for the control side, started next)."""
    watch = net.start(
        'sample_watch', host, [sys.executable, '-c', SAMPLE_WATCH], net.dds_env(host, loop.domain)
    )
    plant = start_side(net, host, 'plant', loop, nodes=PLANT_SIDE, out=bag, extra=extra)
    deadline = time.monotonic() + RUN_TIMEOUT_S
    while 'matched' not in watch.log_path.read_text().split():
        if time.monotonic() > deadline or plant.popen.poll() is not None:
            pytest.fail(f"the watcher did not match the plant's writer\n{net.outputs()}")
        time.sleep(0.05)
    return watch, plant


def wait_all(net: TestNetwork, processes: list[HostProcess]) -> None:
    deadline = time.monotonic() + RUN_TIMEOUT_S
    for process in processes:
        try:
            process.popen.wait(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pytest.fail(f'{process.name} still running after {RUN_TIMEOUT_S} s\n{net.outputs()}')
    for process in processes:
        assert process.popen.returncode == 0, net.outputs()


def reference(scenario_file: Path) -> Record:
    """The single-host run: the in-process loop of the same scenario."""
    return run_in_process(build_stack(load_params_file(scenario_file)))


def assert_same_run(bag: Path, scenario_file: Path) -> int:
    """The bag's y and u equal the in-process run's, sample for sample; returns the samples."""
    record = reference(scenario_file)
    data = read_bag(bag)
    n = int(record.y.size)
    for topic, expected in (('y', record.y), ('u', record.u)):
        values = data.series(topic).values
        # One message per sample of the scenario, as in process.
        assert values.size == n, f'{topic}: {values.size} messages, expected {n}'
        np.testing.assert_allclose(values, expected, rtol=0, atol=1e-9, err_msg=topic)
    return n


def statuses(bag: Path) -> list[Any]:
    """Every DiagnosticStatus recorded on /diagnostics."""
    return [s for array in read_bag(bag).series('/diagnostics').values for s in array.status]


def final_report(bag: Path) -> dict[str, str]:
    reports = [
        {kv.key: kv.value for kv in s.values}
        for s in statuses(bag)
        if s.name.endswith('plant: lockstep') and s.message.startswith('finished')
    ]
    assert len(reports) == 1, reports
    return reports[0]


def test_two_loops_across_hosts_equal_single_host_runs_and_do_not_mix(
    network: TestNetwork, domains: tuple[int, int], tmp_path: Path
) -> None:
    h1, h2 = network.hosts
    # Loop 1: the demo with the supervisor retuning the controller (runtime parameter changes
    # through services across the link); loop 2: Process A with setpoints of its own.
    first = scenario(tmp_path, DEMO, 'demo', scenario={'duration_s': 960.0})
    second = scenario(
        tmp_path, PROCESS_A, 'process_a',
        scenario={'duration_s': 150.0, 'setpoint_values': [0.0, -1.0, 0.5]},
    )  # fmt: skip
    bags = tmp_path / 'bag1', tmp_path / 'bag2'
    rx0, tx0 = h1.link_counters()
    loop_1 = Loop(first, domains[0])
    loop_2 = Loop(second, domains[1])
    plant_1 = start_side(network, h1, 'plant1', loop_1, nodes=PLANT_SIDE, out=bags[0])
    plant_2 = start_side(network, h1, 'plant2', loop_2, nodes=PLANT_SIDE, out=bags[1])
    control_2 = start_side(network, h2, 'control2', loop_2, nodes=NO_SUPERVISOR)
    time.sleep(3.0)  # a late joiner: plant 1 waits for its nodes on h2
    control_1 = start_side(network, h2, 'control1', loop_1, nodes=CONTROL_SIDE)
    wait_all(network, [plant_1, plant_2, control_1, control_2])
    rx1, tx1 = h1.link_counters()

    n1 = assert_same_run(bags[0], first)
    n2 = assert_same_run(bags[1], second)
    assert (n1, n2) == (120, 150)
    for bag, n in ((bags[0], n1), (bags[1], n2)):
        report = final_report(bag)
        assert report['samples'] == str(n)
        assert report['timeouts'] == '0', report
    # The results are printed on the recorder's side only.
    plant_out, control_out = plant_1.output(), control_1.output()
    assert 'IAE' in plant_out and f'bag: {bags[0]}' in plant_out
    assert 'IAE' not in control_out and f'{CONTROL_SIDE} done' in control_out
    # Each recorder's parameter snapshot holds its own loop's nodes (from across the link).
    params_1, params_2 = read_bag(bags[0]).params, read_bag(bags[1]).params
    assert '/supervisor' in params_1 and '/supervisor' not in params_2
    assert params_2['/scenario']['setpoint_values'] == [0.0, -1.0, 0.5]
    # The data crossed the link (UDP only): far more than discovery traffic.
    crossed = (rx1 - rx0) + (tx1 - tx0)
    assert crossed > 200_000, f'{crossed} bytes on the link'
    rates = [f'{float(final_report(b)["samples_per_s"]):.0f}' for b in bags]
    dropped = [host.udp_receive_errors() for host in network.hosts]
    print(
        f'lock-step across the veth link: {", ".join(rates)} samples/s; {crossed} bytes on the '
        f'link; UDP datagrams dropped (receive buffer full) on h1, h2: {dropped}'
    )


def test_link_cut_holds_u_and_the_loop_resumes(
    network: TestNetwork, domains: tuple[int, int], tmp_path: Path
) -> None:
    h1, h2 = network.hosts
    n = 300
    timeout_s = 0.5
    cut_s = 3.0
    scenario_file = scenario(
        tmp_path, PROCESS_A, 'cut',
        scenario={'duration_s': float(n)}, plant={'lockstep': {'timeout_s': timeout_s}},
    )  # fmt: skip
    bag = tmp_path / 'bag'
    domain = domains[0]
    loop = Loop(scenario_file, domain)
    watch, plant = start_watched_plant(network, h1, loop, bag)
    control = start_side(network, h2, 'control', loop, nodes=NO_SUPERVISOR)

    def sample() -> int:
        lines = watch.log_path.read_text().split()
        return int(lines[-1]) if lines and lines[-1].isdigit() else -1

    deadline = time.monotonic() + RUN_TIMEOUT_S
    while sample() < 30:
        if time.monotonic() > deadline or plant.popen.poll() is not None:
            pytest.fail(f'the run did not reach sample 30\n{network.outputs()}')
        time.sleep(0.01)
    with network.link_cut():
        cut_at = sample()
        time.sleep(cut_s)
    wait_all(network, [plant, control])

    report = final_report(bag)
    assert report['samples'] == str(n), report
    held = [
        s for s in statuses(bag) if s.name.endswith('plant: lockstep') and 'holding' in s.message
    ]
    samples = sorted(int(next(kv.value for kv in s.values if kv.key == 'sample')) for s in held)
    # About cut_s / timeout_s samples held; at least two (timing is noisy: no upper bound).
    assert len(samples) >= 2, (cut_at, samples)
    assert int(report['timeouts']) == len(samples)
    assert samples[0] >= cut_at - 1, (cut_at, samples)
    assert samples[-1] < n - 50, f'the loop did not resume: held samples {samples}'
    u_applied = read_bag(bag).series('u_applied').values  # index t: u_applied(t - 1)
    for k in samples:
        # Sample k stepped the plant with the held u: u_applied(k) == u_applied(k - 1).
        assert u_applied[k + 1] == u_applied[k], (k, u_applied[k - 2 : k + 3])
    # After the link came back, the controller's u reached the plant again: u_applied moves.
    resumed = u_applied[samples[-1] + 2 :]
    assert np.ptp(resumed) > 0.1, resumed
    assert 'IAE' in plant.output()
    print(f'link cut at sample {cut_at} for {cut_s} s: samples held {samples}')


def test_plant_side_stopped_ends_the_control_side_in_realtime_mode(
    network: TestNetwork, domains: tuple[int, int], tmp_path: Path
) -> None:
    # Real-time mode across the link, until the plant's machine stops its part (Ctrl-C): the
    # other side sees the plant leave the graph without a final report and ends with a failure.
    h1, h2 = network.hosts
    scenario_file = scenario(
        tmp_path, PROCESS_A, 'long',
        scenario={'duration_s': 100000.0}, plant={'lockstep': {'realtime_scale': 20.0}},
    )  # fmt: skip
    loop = Loop(scenario_file, domains[1])
    bag = tmp_path / 'bag'
    realtime = ('--realtime',)
    watch, plant = start_watched_plant(network, h1, loop, bag, extra=realtime)
    control = start_side(network, h2, 'control', loop, nodes=NO_SUPERVISOR, extra=realtime)
    deadline = time.monotonic() + RUN_TIMEOUT_S
    while sum(w.isdigit() for w in watch.log_path.read_text().split()) < 20:
        if time.monotonic() > deadline or plant.popen.poll() is not None:
            pytest.fail(f'the run did not reach sample 20\n{network.outputs()}')
        time.sleep(0.05)
    os.kill(plant.pid, signal.SIGINT)
    assert plant.popen.wait(timeout=RUN_TIMEOUT_S) == 130, network.outputs()
    assert control.popen.wait(timeout=RUN_TIMEOUT_S) == 1, network.outputs()
    assert 'plant: left the ROS graph before its final report' in control.output()
    assert 'Traceback' not in control.output()
    assert read_bag(bag).series('y').values.size >= 20


# -- the options, without test hosts ---------------------------------------------------------
def test_a_plan_of_part_of_the_stack_names_every_node(tmp_path: Path) -> None:
    stack = build_stack(load_params_file(DEMO))
    bag = tmp_path / 'bag'
    here = run_plan.make_plan(stack, scenario_file=DEMO, bag_path=bag, nodes=' plant, recorder')
    there = run_plan.make_plan(stack, scenario_file=DEMO, bag_path=bag, nodes=CONTROL_SIDE)
    assert here.started == ('recorder', 'plant') and here.records and here.partial
    assert there.started == ('estimator', 'controller', 'supervisor', 'scenario')
    assert not there.records and there.partial
    run_file = tmp_path / 'run.yaml'
    assert [name for name, _ in run_plan.node_commands(there, run_file)] == list(there.started)
    # Both machines generate the same run params: the plant waits for every node, the
    # recorder snapshots every node, wherever they run.
    existing = load_params_file(DEMO)
    doc = here.run_params(existing)
    assert doc == there.run_params(existing)
    every = ['estimator', 'controller', 'supervisor', 'scenario']
    lockstep = doc['plant']['ros__parameters']['lockstep']
    assert set(lockstep['wait_for_nodes']) == {*every, 'recorder'}
    assert doc['recorder']['ros__parameters']['snapshot_nodes'] == ['plant', *every]
    whole = run_plan.make_plan(
        stack, scenario_file=DEMO, bag_path=bag, nodes=f'{PLANT_SIDE},{CONTROL_SIDE}'
    )
    assert whole.local is None and not whole.partial


@pytest.mark.parametrize(
    ('nodes', 'match'),
    [
        ('plant,bogus', "--nodes: 'bogus' is not a node of this scenario"),
        ('supervisor', "--nodes: 'supervisor' is not a node"),  # Process A has none
        ('', '--nodes: expected comma-separated node names'),
        ('plant,,recorder', '--nodes: expected comma-separated node names'),
    ],
)
def test_bad_nodes_are_a_clear_error(tmp_path: Path, nodes: str, match: str) -> None:
    stack = build_stack(load_params_file(PROCESS_A))
    with pytest.raises(ValueError, match=match):
        run_plan.make_plan(stack, scenario_file=PROCESS_A, bag_path=tmp_path, nodes=nodes)


def test_discovery_settings_pass_through(tmp_path: Path) -> None:
    env = launch_env.ros_environment(7, tmp_path, base={})
    assert env['ROS_DOMAIN_ID'] == '7'
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'  # the default: loopback only
    assert env['ROS_LOG_DIR'] == str(tmp_path)
    set_by_user = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'ROS_STATIC_PEERS': '10.0.0.2'}
    env = launch_env.ros_environment(7, tmp_path, base=set_by_user)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    assert env['ROS_STATIC_PEERS'] == '10.0.0.2'
    # Empty is unset (rcl would read it as SUBNET: multicast on every interface).
    empty = launch_env.ros_environment(7, tmp_path, base={'ROS_AUTOMATIC_DISCOVERY_RANGE': ' '})
    assert empty['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    with pytest.raises(ValueError, match=r"ROS_AUTOMATIC_DISCOVERY_RANGE: .* got 'LAN'"):
        launch_env.ros_environment(7, tmp_path, base={'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LAN'})


def test_domain_id_of_a_partial_run(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv('ROS_DOMAIN_ID', raising=False)
    with pytest.raises(ValueError, match='--domain-id: a run with --nodes'):
        launch_env.lease_domain(None, partial=True)
    free = launch_env.lease_domain(None)  # a whole run on one machine: a free one
    free.release()
    assert launch_env.DOMAIN_RANGE[0] <= free.domain_id <= launch_env.DOMAIN_RANGE[1]
    domain = int(os.environ.get('GPC_TEST_DOMAIN_BASE', '20')) + 27
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    lease = launch_env.lease_domain(None, partial=True)
    lease.release()
    assert lease.domain_id == domain
    monkeypatch.setenv('ROS_DOMAIN_ID', 'seven')
    with pytest.raises(ValueError, match=r"ROS_DOMAIN_ID: expected 0\.\.232 or 'free'"):
        launch_env.lease_domain(None)


@pytest.mark.parametrize(
    ('args', 'match'),
    [
        (['--nodes', 'plant,bogus', '--domain-id', '1'], "'bogus' is not a node"),
        (['--nodes', 'plant,recorder'], '--domain-id: a run with --nodes'),
        (['--nodes', 'plant', '--in-process'], '--nodes: not with --in-process'),
    ],
)
def test_cli_nodes_usage_errors(tmp_path: Path, args: list[str], match: str) -> None:
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    env['ROS_LOG_DIR'] = str(tmp_path)
    command = [*GPC_ROS, 'run', str(PROCESS_A), '--out', str(tmp_path / 'bag'), *args]
    done = subprocess.run(
        command, env=env, capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 2, done.stdout + done.stderr
    assert match in done.stderr
    assert 'Traceback' not in done.stderr
