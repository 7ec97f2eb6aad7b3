"""``gpc-ros bag recover`` after ``kill -9`` of a recording recorder (real DDS, own process).

A publisher in the test process sends numbered Float64 messages at ~200 Hz; the recorder
(``flush_period_s`` 0.5) is SIGKILLed mid-stream. Its bag has no metadata.yaml and an MCAP
file without summary or footer. ``recover`` must return every message the publisher sent
more than one second (the issue's bound: flush period plus delivery) before the kill, in
order, bit for bit, and nothing the publisher did not send.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from ros_helpers import VENV_BIN, observer, process_group, shm_clean, wait_until

from gpc_ros.bag.io import BagError, read_bag
from gpc_ros.bag.recover import recover

pytest.importorskip('rclpy')

FLUSH_PERIOD_S = 0.5
LOSS_BOUND_S = 1.0
RATE_HZ = 200.0


def test_recover_after_sigkill_returns_every_flushed_message(
    ros_domain_id: int, tmp_path: Path
) -> None:
    from std_msgs.msg import Float64

    from gpc_ros.nodes.qos import lockstep_qos

    bag = tmp_path / 'killed'
    sent: list[tuple[float, float]] = []  # (monotonic send time, value)
    with (
        observer(ros_domain_id, 'counter_source') as obs,
        process_group(ros_domain_id, tmp_path) as group,
    ):
        pub = obs.node.create_publisher(Float64, '/counter', lockstep_qos())
        recorder = group.start(
            'recorder',
            [
                str(VENV_BIN / 'recorder'), '--ros-args',
                '-p', f'bag_path:={bag}',
                '-p', "topics:=['/counter:std_msgs/msg/Float64']",
                '-p', f'flush_period_s:={FLUSH_PERIOD_S}',
                '-p', 'snapshot_nodes:=[counter_source]',
            ],
        )  # fmt: skip
        try:
            wait_until(lambda: pub.get_subscription_count() >= 1, 30.0, 'the recorder')
        except BaseException:
            print(group.outputs())
            raise
        stop = threading.Event()

        def publish() -> None:
            i = 0
            next_at = time.monotonic()
            while not stop.is_set():
                pub.publish(Float64(data=float(i)))
                sent.append((time.monotonic(), float(i)))
                i += 1
                next_at += 1.0 / RATE_HZ
                time.sleep(max(0.0, next_at - time.monotonic()))

        thread = threading.Thread(target=publish, daemon=True)
        thread.start()
        try:
            # Kill once at least 2 s of messages are older than the loss bound.
            wait_until(lambda: len(sent) > 3.0 * RATE_HZ, 30.0, 'three seconds of messages')
            killed_at = time.monotonic()
            os.kill(recorder.pid, signal.SIGKILL)
            recorder.popen.wait(timeout=10)
            recorder.killed = True
        finally:
            stop.set()
            thread.join(timeout=5)
    shm_clean()

    assert not (bag / 'metadata.yaml').exists()
    with pytest.raises(BagError, match='gpc-ros bag recover'):
        read_bag(bag)
    result = recover(bag)
    assert result.truncated, 'the killed file should end in an unfinished record'
    meta = yaml.safe_load((result.out / 'metadata.yaml').read_text())
    assert meta['rosbag2_bagfile_information']['version'] == 9
    assert meta['rosbag2_bagfile_information']['storage_identifier'] == 'mcap'
    data = read_bag(result.out)
    got = np.asarray(data.series('counter').values)
    old = [v for t, v in sent if t < killed_at - LOSS_BOUND_S]
    assert len(old) > 2 * RATE_HZ * 0.9
    # every message older than the bound, in order; the rest is a prefix of what was sent
    np.testing.assert_array_equal(got[: len(old)], old)
    np.testing.assert_array_equal(got, [v for _, v in sent[: got.size]])
    # the start-of-run records reached the disk too (run info, parameter snapshot)
    assert data.run_info['source'] == 'recorder'
    assert '/counter_source' in data.params
