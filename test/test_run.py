"""``gpc-ros run`` end to end: bags of the node stack and of the in-process loop, read back."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml
from ros_helpers import ros_env, shm_clean

from gpc_ros.bag.io import read_bag
from gpc_ros.cli.run import find_scenario
from gpc_ros.nodes import launch_env, run_plan
from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import build_stack

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / 'test' / 'data' / 'process_a_gpc.yaml'
GPC_ROS = [sys.executable, '-m', 'gpc_ros']


def gpc_ros_run(
    *args: str, domain_id: int | None, tmp_path: Path, timeout_s: float = 90.0
) -> subprocess.CompletedProcess[str]:
    env = ros_env(domain_id or 0, tmp_path / 'roslog')
    command = [*GPC_ROS, 'run', *args, '--quiet']
    if domain_id is not None:
        command += ['--domain-id', str(domain_id)]
    return subprocess.run(
        command, env=env, capture_output=True, text=True, timeout=timeout_s, check=False
    )


def check_bag(bag: Path, n_samples: int | None = None) -> None:
    """metadata.yaml v9 + mcap; opens with AnyReader (read_bag) and the mcap reader."""
    from mcap.reader import make_reader

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9
    assert meta['storage_identifier'] == 'mcap'
    (mcap_file,) = bag.glob('*.mcap')
    with mcap_file.open('rb') as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count > 0
    data = read_bag(bag)
    if n_samples is not None:
        assert data.series('y').values.size >= n_samples


def test_in_process_run_writes_a_bag_and_a_table(tmp_path: Path) -> None:
    bag = tmp_path / 'bag'
    plot = tmp_path / 'run.png'
    done = gpc_ros_run(
        str(SCENARIO), '--in-process', '--out', str(bag), '--plot', str(plot),
        domain_id=None, tmp_path=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert 'IAE' in done.stdout and 'overshoot' in done.stdout
    assert f'bag: {bag}' in done.stdout
    assert plot.stat().st_size > 10_000
    check_bag(bag, 200)
    data = read_bag(bag)
    assert data.n_samples == 200
    assert data.params['/controller']['n2'] == 10
    assert data.run_info['source'] == 'in-process'
    assert data.run_info['scenario_file'] == str(SCENARIO)
    assert data.run_info['scenario'] == SCENARIO.read_text()
    # no supervisor: no target columns, no decisions
    assert 'target' not in done.stdout and 'supervisor decisions' not in done.stdout


def test_in_process_supervised_run_prints_targets_and_decisions(tmp_path: Path) -> None:
    """Issue 15 item 6: the results table shows the supervisor's targets beside what it
    measured, and its decisions under it (time, change, reason). The pre-issue-15 demo
    shortened to 720 s: targets τ63 80 s, overshoot 20 %, S_u² 4; retunes at 560 and 632 s."""
    bag = tmp_path / 'bag'
    scenario = ROOT / 'test' / 'data' / 'stirred_tank_2400s.yaml'
    done = gpc_ros_run(
        str(scenario), '--in-process', '--duration', '720', '--out', str(bag),
        domain_id=None, tmp_path=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    header = lines[0].split()
    assert header[header.index('(fit)') + 1 : header.index('(fit)') + 2] == ['limit']
    assert header.count('target') == 2 and 'S_u²' in header
    rows = {line.split()[0]: line.split() for line in lines[2:4]}
    step = rows['1']  # the step at 400 s: its overshoot limit and τ63 target
    assert step[1] == 'step' and step[9:11] == ['20.0', '%'] and step[12] == '80'
    regulatory = rows['0']  # S_u² at the segment's last sample, then its target
    perf = read_bag(bag).series('supervisor/performance')
    s_u2 = perf.column('variance')[list(perf.samples).index(49)]  # the step at sample 50
    assert regulatory[-3:-1] == [f'{s_u2:.4g}', '4']
    text = done.stdout
    # the verdicts, from the table's own τ63 (45.12 s over the segment; the supervisor's 41.76 s
    # is over its window) and the supervisor's S_u² at the ends of the two segments
    assert 'τ63 target 80 s: not met (the median of the last 1 is 45.12 s,' in text
    assert 'S_u² target 4: not met (the median of the last 2 is ' in text
    assert 'supervisor decisions: 2' in text
    decision = next(line for line in lines if line.split()[:1] == ['560'])
    assert 'n2 = 15' in decision and 'servo: τ63 = 41.76 s vs target 80 s (fit)' in decision
    assert any(line.split()[:1] == ['632'] and 'C_c = [1, -0.64]' in line for line in lines)
    assert f'(in full: gpc-ros bag report {bag})' in text


@pytest.mark.parametrize(
    ('args', 'match'),
    [
        (['no_such_scenario', '--in-process'], 'unknown scenario'),
        ([str(SCENARIO), '--in-process', '--out', '{tmp}'], 'exists already'),
        ([str(SCENARIO), '--in-process', '--duration', '-1'], '--duration'),
        ([str(SCENARIO), '--domain-id', '999'], '--domain-id'),
    ],
)
def test_bad_input_is_a_clear_error(tmp_path: Path, args: list[str], match: str) -> None:
    args = [a.replace('{tmp}', str(tmp_path)) for a in args]
    done = gpc_ros_run(*args, domain_id=None, tmp_path=tmp_path)
    assert done.returncode == 2
    assert match in done.stderr
    assert 'Traceback' not in done.stderr


@pytest.mark.parametrize(
    ('scenario', 'extra', 'samples'),
    [
        (str(SCENARIO), (), 200),
        # The whole default demo, supervisor on (the README: the in-process run gives "the
        # same run sample for sample"): 81 decisions, each a runtime parameter change through
        # the controller's services or a reasoned hold, the flow events of the scenario told
        # to the supervisor node (disturbance_samples).
        ('demo_stirred_tank', (), 1500),
    ],
    ids=['process_a', 'demo_with_supervisor'],
)
def test_multi_process_run_equals_in_process(
    scenario: str, extra: tuple[str, ...], samples: int, ros_domain_id: int, tmp_path: Path
) -> None:
    bag, offline = tmp_path / 'ros', tmp_path / 'offline'
    done = gpc_ros_run(
        scenario, *extra, '--out', str(bag), domain_id=ros_domain_id, tmp_path=tmp_path
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert 'IAE' in done.stdout and 'first sample after' in done.stdout
    check_bag(bag, samples)
    ref = gpc_ros_run(
        scenario, *extra, '--in-process', '--out', str(offline), domain_id=None,
        tmp_path=tmp_path,
    )  # fmt: skip
    assert ref.returncode == 0, ref.stderr
    ros, local = read_bag(bag), read_bag(offline)
    # The same samples in both bags: 0 .. samples - 1 of every per-sample topic (the stack's
    # plant used to publish the sample after its last step too, and its controller answer it).
    for topic in ('/clock', 'y', 'u', 'u_applied', 'setpoint'):
        counts = (ros.series(topic).values.size, local.series(topic).values.size)
        assert counts == (samples, samples), (topic, counts)
    for topic in ('y', 'u', 'u_applied'):
        a, b = ros.series(topic).values[:samples], local.series(topic).values[:samples]
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9, err_msg=topic)
    if '/supervisor/decision' in local.topics:  # the same decisions, reasons included
        decisions = local.series('supervisor/decision').values
        assert ros.series('supervisor/decision').values == decisions
        assert len(decisions) > 50, len(decisions)
    # The recorder has every sample from 0 on /clock, and the start snapshot of every node.
    stack = build_stack(load_params_file(find_scenario(scenario)))
    ts = stack.sample_time_s
    np.testing.assert_allclose(ros.clock_s[:samples], np.arange(samples) * ts, atol=1e-9)
    nodes = run_plan.make_plan(stack, scenario_file=SCENARIO, bag_path=bag).nodes
    assert set(ros.params) == {f'/{node}' for node in nodes}
    assert all(ros.params[f'/{node}'] for node in nodes)


def test_single_process_demo_shortened(ros_domain_id: int, tmp_path: Path) -> None:
    bag = tmp_path / 'demo'
    done = gpc_ros_run(
        'demo_stirred_tank', '--single-process', '--duration', '480', '--out', str(bag),
        domain_id=ros_domain_id, tmp_path=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    check_bag(bag, 60)
    info = read_bag(bag).run_info  # the launcher names the scenario to the recorder
    assert info['source'] == 'recorder'
    assert Path(info['scenario_file']).name == 'demo_stirred_tank.yaml'


def test_node_failure_gives_a_non_zero_exit(ros_domain_id: int, tmp_path: Path) -> None:
    # lockstep.* is checked by the plant node only: the launcher starts, the plant exits 1.
    scenario = tmp_path / 'bad.yaml'
    doc = yaml.safe_load(SCENARIO.read_text())
    doc['plant']['ros__parameters']['lockstep'] = {'timeout_s': -1.0}
    scenario.write_text(yaml.safe_dump(doc))
    done = gpc_ros_run(
        str(scenario), '--out', str(tmp_path / 'bag'), domain_id=ros_domain_id, tmp_path=tmp_path
    )
    assert done.returncode == 1, done.stdout + done.stderr
    assert 'plant' in done.stderr
    assert 'Traceback' not in done.stderr


def _samples_on_disk(bag: Path) -> int:
    """Messages on /y in the complete chunks of a bag that is still being written."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    count = 0
    for path in bag.glob('*.mcap'):
        y_channels: set[int] = set()
        try:
            with path.open('rb') as f:
                for record in StreamReader(f, skip_magic=False, emit_chunks=False).records:
                    if isinstance(record, Channel) and record.topic == '/y':
                        y_channels.add(record.id)
                    elif isinstance(record, Message) and record.channel_id in y_channels:
                        count += 1
        except Exception:  # the unfinished tail of a file being written raises; count so far
            pass
    return count


def test_sigint_leaves_a_complete_bag(ros_domain_id: int, tmp_path: Path) -> None:
    bag = tmp_path / 'bag'
    scenario = tmp_path / 'long.yaml'
    doc = yaml.safe_load(SCENARIO.read_text())
    doc['scenario']['ros__parameters']['duration_s'] = 100000.0
    scenario.write_text(yaml.safe_dump(doc))
    env = ros_env(ros_domain_id, tmp_path / 'roslog')
    # real time, plant and controller (a real-time plant with a lock-step controller is refused)
    command = [*GPC_ROS, 'run', str(scenario), '--realtime-scale', '20', '--out', str(bag)]
    command += ['--quiet', '--domain-id', str(ros_domain_id)]
    proc = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        # Interrupt once samples have reached the disk (the recorder closes a chunk every
        # second), however long the start-up takes on a loaded machine.
        deadline = time.monotonic() + 60.0
        while _samples_on_disk(bag) < 20 and time.monotonic() < deadline:
            time.sleep(0.2)
        os.kill(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=30.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
            shm_clean()
    assert proc.returncode == 130, err.decode()
    check_bag(bag, 10)
    assert b'IAE' in out


def test_discovery_profile_only_times_announcements(tmp_path: Path) -> None:
    env = launch_env.ros_environment(7, tmp_path, base={})
    path = launch_env.discovery_profile(env, tmp_path)
    assert path is not None and env['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(path)
    root = ET.parse(path).getroot()
    ns = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    (participant,) = root.findall('f:participant', ns)
    assert participant.get('is_default_profile') == 'true'
    config = participant.find('f:rtps/f:builtin/f:discovery_config', ns)
    assert config is not None
    assert {child.tag.split('}')[1] for child in config} == {
        'initialAnnouncements',
        'leaseAnnouncement',
    }
    # No locators, peers or transports: rmw_fastrtps's LOCALHOST settings apply unchanged.
    tags = {element.tag.split('}')[1] for element in root.iter()}
    assert tags == {
        'profiles', 'participant', 'rtps', 'builtin', 'discovery_config',
        'initialAnnouncements', 'count', 'period', 'sec', 'nanosec', 'leaseAnnouncement',
    }  # fmt: skip


@pytest.mark.parametrize(
    'base',
    [
        {'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'},
        {'FASTDDS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'},
        {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'},
        {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'},
    ],
    ids=['fastrtps_profile', 'fastdds_profile', 'subnet', 'other_rmw'],
)
def test_discovery_profile_leaves_the_callers_settings(
    tmp_path: Path, base: dict[str, str]
) -> None:
    env = launch_env.ros_environment(7, tmp_path, base=base)
    assert launch_env.discovery_profile(env, tmp_path) is None
    assert env.get('FASTRTPS_DEFAULT_PROFILES_FILE') == base.get('FASTRTPS_DEFAULT_PROFILES_FILE')
    assert not (tmp_path / 'fastdds_discovery.xml').exists()


_OUTSIDE_LINK = """
set -e
ip link set lo up
ip link add gpcout0 type veth peer name gpcout1
for dev in gpcout0 gpcout1; do
  sysctl -qw net.ipv6.conf.$dev.disable_ipv6=1 2>/dev/null || true
  ip link set $dev up
done
ip addr add 10.213.99.1/24 dev gpcout0
ip route add default dev gpcout0
sent() { awk '/gpcout0:/ {print $11}' /proc/net/dev; }
before=$(sent)
for name in a b; do
  "$PYTHON" -c "import rclpy, time; rclpy.init(); n = rclpy.create_node('lo_$name'); \
time.sleep(2.0)" &
done
wait
echo "sent $(( $(sent) - before ))"
"""


@pytest.mark.skipif(
    not (hasattr(os, 'geteuid') and os.geteuid() == 0 and shutil.which('unshare')),
    reason='needs root, unshare and ip to make a namespace with an outside link',
)
@pytest.mark.parametrize(('discovery', 'outside'), [('LOCALHOST', False), ('SUBNET', True)])
def test_run_profile_keeps_discovery_on_loopback(
    discovery: str, outside: bool, ros_domain_id: int, tmp_path: Path
) -> None:
    # Two participants with the run's profile, in a namespace of their own with a second
    # link and a default route through it; packets sent on that link are counted. SUBNET is
    # the control: its multicast discovery goes out there, so the count can see a leak.
    env = ros_env(ros_domain_id, tmp_path / 'roslog')
    env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)  # the suite's own (test/conftest.py)
    env['PYTHON'] = sys.executable
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    profile = launch_env.discovery_profile(env, tmp_path)
    assert profile is not None
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery
    command = ['unshare', '-n', 'bash', '-c', _OUTSIDE_LINK]
    done = subprocess.run(
        command, env=env, capture_output=True, text=True, timeout=60, check=False
    )
    if done.returncode != 0 and 'sent' not in done.stdout:
        pytest.skip(f'no namespace with a veth link here: {done.stderr.strip()[-200:]}')
    sent = int(done.stdout.split('sent')[-1])
    assert (sent > 0) == outside, done.stdout + done.stderr
