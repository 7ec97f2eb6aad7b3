"""Recorder node: a rosbag2 v9 MCAP bag, readable by rosbags and mcap after SIGINT/SIGTERM."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from rcl_interfaces.msg import Log
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import VENV_BIN, Recording, observer, process_group, ros_env, wait_until
from test_ros_lockstep import ECHO

import gpc_ros
from gpc_ros.nodes.echo_demo import EchoControllerConfig, EchoPlantConfig, simulate

rosbags_highlevel = pytest.importorskip('rosbags.highlevel')
mcap_reader = pytest.importorskip('mcap.reader')
mcap_ros2_decoder = pytest.importorskip('mcap_ros2.decoder')


def _read_bag(bag: Path) -> dict[str, list[Any]]:
    """The messages of a bag by topic (rosbags' classes, of several types: read by attribute)."""
    from rosbags.typesys import Stores, get_typestore

    messages: dict[str, list[Any]] = {}
    with rosbags_highlevel.AnyReader(
        [bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)
    ) as reader:
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            messages.setdefault(connection.topic, []).append(msg)
    return messages


def test_records_echo_loop_snapshot_and_parameter_events(
    ros_domain_id: int, tmp_path: Path
) -> None:
    samples = 300
    bag = tmp_path / 'run1'
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = Recording(obs, ())
        recorder = group.start(
            'recorder',
            [
                str(VENV_BIN / 'recorder'),
                '--ros-args',
                '-p',
                f'bag_path:={bag}',
                '-p',
                "topics:=['/clock', 'y', 'u', '/diagnostics']",
                '-p',
                'snapshot_nodes:=[echo_plant, echo_controller]',
            ],
        )
        group.start_module('controller', ECHO, 'controller')
        group.start_module(
            'plant',
            ECHO,
            'plant',
            '--ros-args',
            '-p',
            f'lockstep.max_samples:={samples}',
            '-p',
            'lockstep.wait_for_nodes:=[echo_controller, recorder]',
            '-p',
            "lockstep.wait_for_subscribers:=['y:2', 'u:2', '/clock:1']",
        )
        try:
            wait_until(lambda: rec.finished() is not None, 30.0, 'the plant to finish')
        except BaseException:
            print(group.outputs(), obs.node_names())
            raise
        client = AsyncParameterClient(obs.node, 'echo_controller')
        assert client.wait_for_services(timeout_sec=10.0)
        future = client.set_parameters([Parameter('setpoint', value=3.0)])
        wait_until(future.done, 10.0, 'the parameter set')
        time.sleep(0.5)  # the recorder's snapshot and last messages
        assert recorder.stop() == 0, group.outputs()
        assert not recorder.killed

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9
    assert meta['storage_identifier'] == 'mcap'
    messages = _read_bag(bag)
    ys, us = simulate(samples, EchoPlantConfig(), EchoControllerConfig())
    assert [m.data for m in messages['/y']] == pytest.approx(ys[:samples], abs=1e-12, rel=0)
    assert [m.data for m in messages['/u']] == pytest.approx(us, abs=1e-12, rel=0)
    clock = [m.clock.sec * 10**9 + m.clock.nanosec for m in messages['/clock']]
    assert clock == [round(t * 0.1e9) for t in range(samples)]
    snapshots = {
        node: doc[node]['ros__parameters']
        for doc in (yaml.safe_load(m.data) for m in messages['/gpc/param_snapshot'])
        for node in doc
    }
    assert snapshots['/echo_controller']['setpoint'] == 1.0
    assert snapshots['/echo_plant']['lockstep']['max_samples'] == samples
    changed = [
        (e.node, p.name, p.value.double_value)
        for e in messages['/parameter_events']
        for p in e.changed_parameters
    ]
    assert ('/echo_controller', 'setpoint', 3.0) in changed
    # the end snapshot: the start snapshot with the later parameter events applied
    end = {
        node: doc[node]['ros__parameters']
        for doc in (yaml.safe_load(m.data) for m in messages['/gpc/param_snapshot_end'])
        for node in doc
    }
    assert set(end) == set(snapshots)
    assert end['/echo_controller'] == {**snapshots['/echo_controller'], 'setpoint': 3.0}
    assert end['/echo_plant'] == snapshots['/echo_plant']
    # run info: package version (also in metadata.yaml's custom_data), recorder settings
    (info_msg,) = messages['/gpc/run_info']
    info = yaml.safe_load(info_msg.data)
    assert info['package'] == 'gpc_ros' and info['package_version'] == gpc_ros.__version__
    assert info['source'] == 'recorder' and info['recorder']['flush_period_s'] == 1.0
    assert meta['custom_data']['gpc_ros.package_version'] == gpc_ros.__version__

    # the mcap library reads the same file
    (mcap_file,) = bag.glob('*.mcap')
    with mcap_file.open('rb') as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[mcap_ros2_decoder.DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        y_mcap = [m.data for _, ch, _, m in reader.iter_decoded_messages() if ch.topic == '/y']
    assert y_mcap == [m.data for m in messages['/y']]


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_a_stop_signal_closes_the_bag_and_its_last_log_line_goes_out(
    ros_domain_id: int, tmp_path: Path, sig: int
) -> None:
    """The bag is closed and the recorder's last log line ("closed ... with N messages") is
    published on /rosout, not refused with "Failed to publish log message to rosout:
    publisher's context is invalid" (the context was shut down by rclpy's signal handler
    before the node's own shutdown logged)."""
    bag = tmp_path / 'empty'
    lines: list[str] = []
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        qos = QoSProfile(
            depth=1000,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )

        def on_log(msg: Any) -> None:
            lines.append(f'{msg.name}: {msg.msg}')

        obs.node.create_subscription(Log, '/rosout', on_log, qos)
        recorder = group.start(
            'recorder', [str(VENV_BIN / 'recorder'), '--ros-args', '-p', f'bag_path:={bag}']
        )
        wait_until(
            lambda: any(line.startswith('recorder: recording into') for line in lines),
            30.0,
            'the recorder on /rosout',
        )
        recorder.popen.send_signal(sig)
        assert recorder.popen.wait(timeout=10) == 0, group.outputs()
        try:
            wait_until(
                lambda: f'recorder: closed {bag} with 0 messages' in lines,
                5.0,
                'the last log line',
            )
        except BaseException:
            print(f'/rosout: {lines}\n{recorder.output()}')
            raise
    assert 'Failed to publish log message' not in recorder.output()
    assert 'context is invalid' not in recorder.output()
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9
    _read_bag(bag)


def test_an_existing_bag_path_is_an_error(ros_domain_id: int, tmp_path: Path) -> None:
    bag = tmp_path / 'bag'
    bag.mkdir()
    result = subprocess.run(
        [str(VENV_BIN / 'recorder'), '--ros-args', '-p', f'bag_path:={bag}'],
        env=ros_env(ros_domain_id, tmp_path),
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert result.returncode == 1
    assert str(bag) in result.stderr
    assert 'exists' in result.stderr


RECORDED_TYPES = (
    'std_msgs/msg/Float64',
    'std_msgs/msg/Float64MultiArray',
    'std_msgs/msg/UInt64',
    'std_msgs/msg/String',
    'rosgraph_msgs/msg/Clock',
    'diagnostic_msgs/msg/DiagnosticArray',
    'rcl_interfaces/msg/ParameterEvent',
)
"""Every type the stack's bags hold (the per-sample topics, diagnostics, parameter events)."""


def test_message_definitions_equal_the_jazzy_store() -> None:
    # The recorder's connections (msgdef and RIHS01 type hash in the MCAP schema and in
    # metadata.yaml) from the installed .msg files are those of rosbags' Jazzy store.
    from rosbags.typesys import Stores, get_typestore

    from gpc_ros.nodes.recorder_node import MessageDefinitions

    definitions, jazzy = MessageDefinitions(), get_typestore(Stores.ROS2_JAZZY)
    for msgtype in RECORDED_TYPES:
        store = definitions.store_for(msgtype)
        assert store is definitions.local, f'{msgtype}: no .msg file found'
        assert store.generate_msgdef(msgtype, ros_version=2) == jazzy.generate_msgdef(
            msgtype, ros_version=2
        ), msgtype
        assert store.hash_rihs01(msgtype) == jazzy.hash_rihs01(msgtype), msgtype


def test_message_definitions_without_a_msg_file_come_from_the_jazzy_store(
    tmp_path: Path,
) -> None:
    from gpc_ros.nodes.recorder_node import MessageDefinitions

    definitions = MessageDefinitions()
    definitions.share_dirs = [tmp_path]  # no .msg files at all
    store = definitions.store_for('std_msgs/msg/Float64')
    assert store is definitions.jazzy() and 'std_msgs/msg/Float64' in store.fielddefs
