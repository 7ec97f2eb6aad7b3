"""``gpc-ros bag play``: a recorded run republished over real DDS drives a live estimator node."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from test_bag_reestimate import cli_error, foreign_bag

from gpc_ros.bag.io import read_bag
from gpc_ros.bag.play import PlayOptions, load_plan
from gpc_ros.cli.main import main as gpc_ros_main
from gpc_ros.core.settings import field_specs
from gpc_ros.estimation.config import EstimatorConfig

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / 'test' / 'data' / 'process_a_gpc.yaml'
GPC_ROS = [sys.executable, '-c', 'import sys; from gpc_ros.cli.main import main; sys.exit(main())']
RATE = 100.0
INPUTS = ('y', 'u_applied', 'setpoint', 'scenario/done')
"""What the estimator node takes: ``setpoint`` is paired with the scenario's ack (the k-th
``setpoint`` message is the sample in the k-th ``/scenario/done``), so the ack is played too."""


@pytest.fixture(scope='module')
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An in-process run of Process A under self-tuning GPC: 200 samples, Ts = 1 s."""
    path = tmp_path_factory.mktemp('play') / 'process_a'
    code = gpc_ros_main(['run', str(SCENARIO), '--in-process', '--out', str(path), '--quiet'])
    assert code == 0
    return path


# -- ROS-free: the plan -------------------------------------------------------------------------
def test_plan_keeps_bag_order_and_offsets(bag: Path) -> None:
    data = read_bag(bag)
    plan = load_plan(bag, topics=['y', 'u_applied'], clock=True)
    assert set(plan.types) == {'/y', '/u_applied', '/clock'}
    assert [plan.count(t) for t in ('/y', '/u_applied', '/clock')] == [200, 200, 200]
    # /clock first in each sample (the in-process bag's order), stamps t Ts apart.
    assert [m.topic for m in plan.messages[:3]] == ['/clock', '/y', '/u_applied']
    clock_offsets = [m.offset_ns for m in plan.messages if m.topic == '/clock']
    np.testing.assert_array_equal(clock_offsets, np.round(data.clock_s * 1e9).astype(int))
    default = load_plan(bag)
    assert '/clock' not in default.types and '/y' in default.types


def test_clock_is_synthesized_from_log_stamps_when_not_recorded(tmp_path: Path) -> None:
    from rosbags.typesys import Stores, get_typestore
    from rosbags.typesys.stores.ros2_jazzy import rosgraph_msgs__msg__Clock as Clock

    store = get_typestore(Stores.ROS2_JAZZY)
    stamps = [5_000_000_000, 5_500_000_000, 7_000_000_000]
    path = foreign_bag(tmp_path / 'noclock', '/y', 'std_msgs/msg/Float64', [0.0, 1.0, 2.0], stamps)
    plan = load_plan(path, clock=True)
    clocks = [m for m in plan.messages if m.topic == '/clock']
    decoded = []
    for m in clocks:
        msg = store.deserialize_cdr(m.raw, 'rosgraph_msgs/msg/Clock')
        assert isinstance(msg, Clock)
        decoded.append(msg.clock)
    assert [(c.sec, c.nanosec) for c in decoded] == [(5, 0), (5, 500_000_000), (7, 0)]
    assert [m.offset_ns for m in clocks] == [0, 500_000_000, 2_000_000_000]
    assert [m.topic for m in plan.messages] == ['/clock', '/y'] * 3


@pytest.mark.parametrize(
    ('args', 'match'),
    [
        (['{tmp}/missing'], 'does not exist'),
        (['{bag}', '--topics', 'nope'], 'no /nope'),
        (['{bag}', '--rate', '0'], '--rate'),
        (['{bag}', '--rate', 'nan'], '--rate'),
        (['{bag}', '--wait-subscribers', 'y:x'], '--wait-subscribers'),
        (['{bag}', '--topics', 'y', '--wait-subscribers', 'u:1'], 'not played'),
        (['{tmp}/corrupt.mcap'], 'cannot read'),
    ],
)
def test_bad_input_is_a_clear_error(
    bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], match: str
) -> None:
    (tmp_path / 'corrupt.mcap').write_bytes(b'\x89MCAP0\r\n' + b'garbage' * 50)
    values = {'{tmp}': str(tmp_path), '{bag}': str(bag)}
    assert match in cli_error(capsys, ['bag', 'play', *args], values)


def test_without_rclpy_play_is_a_clear_error_and_the_rest_works(bag: Path, tmp_path: Path) -> None:
    plot = ['bag', 'plot', str(bag), '--figures', 'output', '--out', str(tmp_path)]
    code = (
        "import sys; sys.modules['rclpy'] = None\n"
        'from gpc_ros.cli.main import main\n'
        f"print(main(['bag', 'play', {str(bag)!r}]))\n"
        f'print(main({plot!r}))\n'
        f"print(main(['bag', 'reestimate', {str(bag)!r}, '--json']))\n"
    )
    done = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0, done.stderr
    codes = [line for line in done.stdout.splitlines() if line in {'0', '1', '2'}]
    assert codes == ['2', '0', '0'], done.stdout + done.stderr
    assert 'needs rclpy' in done.stderr and 'Traceback' not in done.stderr
    assert (tmp_path / 'output.png').stat().st_size > 10_000


def test_options_validate() -> None:
    assert PlayOptions(wait_subscribers=('2', '/clock:1')).subscriber_counts(['/y', '/clock']) == {
        '/y': 2,
        '/clock': 1,
    }


# -- over DDS -----------------------------------------------------------------------------------
class Collect:
    """Messages per topic with their receive times (monotonic), collected in the observer."""

    def __init__(self, node: Any, topics: dict[str, type]) -> None:
        from gpc_ros.nodes.qos import lockstep_qos

        self.lock = threading.Lock()
        self.values: dict[str, list[Any]] = {t: [] for t in topics}
        self.times: dict[str, list[float]] = {t: [] for t in topics}
        for topic, msg_type in topics.items():
            node.create_subscription(msg_type, topic, self._receiver(topic), lockstep_qos())

    def _receiver(self, topic: str) -> Any:
        def receive(msg: Any) -> None:
            if hasattr(msg, 'clock'):
                value: Any = msg.clock.sec + msg.clock.nanosec * 1e-9
            elif hasattr(msg, 'layout'):
                value = list(msg.data)
            else:
                value = msg.data
            with self.lock:
                self.values[topic].append(value)
                self.times[topic].append(time.monotonic())

        return receive

    def count(self, topic: str) -> int:
        with self.lock:
            return len(self.values[topic])


def test_play_feeds_a_live_estimator_node(bag: Path, ros_domain_id: int, tmp_path: Path) -> None:
    """``bag play --topics y u_applied setpoint scenario/done --clock`` drives the real estimator
    node: its model equals the recorded model sample for sample; the played values equal the
    bag's, in order; the timing follows ``--rate`` (the play takes at least the scaled time)."""
    ros_helpers = pytest.importorskip('ros_helpers')
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64, Float64MultiArray

    data = read_bag(bag)
    specs, _ = field_specs(EstimatorConfig())
    values = {k: v for k, v in data.params['/estimator'].items() if k in specs}
    values['handshake.subscribers'] = ['model:1']  # ready once the observer reads its model
    params = tmp_path / 'estimator.yaml'
    params.write_text(yaml.safe_dump({'/estimator': {'ros__parameters': values}}))
    topics = {'/y': Float64, '/u_applied': Float64, '/setpoint': Float64, '/clock': Clock}
    # (the observer does not read /scenario/done: the estimator is its one reader)
    with (
        ros_helpers.process_group(ros_domain_id, tmp_path) as group,
        ros_helpers.observer(ros_domain_id) as obs,
    ):
        seen = Collect(obs.node, {**topics, '/model': Float64MultiArray})
        group.start_module(
            'estimator', 'gpc_ros.nodes.estimator_node', '--ros-args', '--params-file', str(params)
        )
        player = group.start(
            'player',
            [*GPC_ROS, 'bag', 'play', str(bag), '--topics', *INPUTS, '--clock',
             '--rate', str(RATE), '--wait-subscribers', '2', '/clock:1', '/scenario/done:1',
             '--wait-for', '/estimator/done'],
        )  # fmt: skip
        assert player.popen.wait(timeout=90) == 0, group.outputs()
        ros_helpers.wait_until(lambda: seen.count('/model') >= 200, 30.0, 'the 200 estimates')
    for topic in ('/y', '/u_applied', '/setpoint'):
        assert seen.values[topic] == data.series(topic).values.tolist(), topic
    assert seen.values['/clock'] == pytest.approx(data.clock_s.tolist(), abs=1e-9)
    recorded = data.series('model').values
    np.testing.assert_array_equal(np.asarray(seen.values['/model']), recorded)
    # Not faster than the recorded timing scaled by --rate (199 s of samples at x100).
    span = seen.times['/y'][-1] - seen.times['/y'][0]
    assert span >= 0.8 * (data.clock_s[-1] - data.clock_s[0]) / RATE


def test_loop_repeats_the_bag_and_ctrl_c_stops_it(
    bag: Path, ros_domain_id: int, tmp_path: Path
) -> None:
    ros_helpers = pytest.importorskip('ros_helpers')
    from std_msgs.msg import Float64

    y = read_bag(bag).series('y').values.tolist()
    with (
        ros_helpers.process_group(ros_domain_id, tmp_path) as group,
        ros_helpers.observer(ros_domain_id) as obs,
    ):
        seen = Collect(obs.node, {'/y': Float64})
        player = group.start(
            'player',
            [*GPC_ROS, 'bag', 'play', str(bag), '--topics', 'y', '--rate', '1000', '--loop',
             '--wait-subscribers', '1'],
        )  # fmt: skip
        ros_helpers.wait_until(lambda: seen.count('/y') >= 2 * len(y) + 10, 60.0, 'two passes')
        assert player.stop() == 130, group.outputs()
        assert 'Traceback' not in player.output()
    assert seen.values['/y'][: 2 * len(y)] == y + y
