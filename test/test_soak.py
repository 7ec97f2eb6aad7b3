"""The real-time soak's count of missed samples (``soak.run._bag_figures``), from bags written
here: a missed sample is one not on the clock or stepped with u held; late acknowledgements
and dropped late messages are counted apart."""

from __future__ import annotations

from pathlib import Path

import pytest

from soak.run import _bag_figures


def _bag(path: Path, clock_samples: int, final: dict[str, str] | None) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    time = types['builtin_interfaces/msg/Time']
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    clock = writer.add_connection('/clock', 'rosgraph_msgs/msg/Clock', typestore=store)
    diag = writer.add_connection(
        '/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', typestore=store
    )
    for t in range(clock_samples):
        msg = types['rosgraph_msgs/msg/Clock'](time(t, 0))
        writer.write(clock, 10 + t, store.serialize_cdr(msg, clock.msgtype))
    statuses = [('sample 4: late/missing u', {'sample': '4', 'missing': 'u'})]
    if final is not None:
        statuses.append(('finished', final))
    for k, (message, values) in enumerate(statuses):
        status = types['diagnostic_msgs/msg/DiagnosticStatus'](
            level=0, name='plant: lockstep', message=message, hardware_id='',
            values=[types['diagnostic_msgs/msg/KeyValue'](key, v) for key, v in values.items()],
        )  # fmt: skip
        header = types['std_msgs/msg/Header'](time(k, 0), '')
        array = types['diagnostic_msgs/msg/DiagnosticArray'](header=header, status=[status])
        writer.write(diag, 1000 + k, store.serialize_cdr(array, diag.msgtype))
    writer.close()
    return path


FINAL = {'samples': '20', 'timeouts': '7', 'held_samples': '2', 'late_acks': '5'}


@pytest.mark.parametrize(
    ('clock_samples', 'final', 'missed', 'held'),
    [
        (21, {**FINAL, 'dropped_inputs': '3'}, 2, 2),  # every sample on the clock: the held u
        (19, {**FINAL, 'dropped_inputs': '3'}, 4, 2),  # and two samples never stepped
        (21, {**FINAL, 'held_samples': '0', 'dropped_inputs': '0'}, 0, 0),  # late acks only
        (21, None, 20, None),  # no final report: nothing is known good
    ],
)
def test_missed_samples_are_gaps_and_held_u(
    tmp_path: Path,
    clock_samples: int,
    final: dict[str, str] | None,
    missed: int,
    held: int | None,
) -> None:
    bag = _bag(tmp_path / 'bag', clock_samples, final)
    figures = _bag_figures(bag, 20)
    assert figures['clock_samples'] == clock_samples
    assert figures['missed_samples'] == missed
    assert figures['held_samples'] == held
    if final is not None:
        assert figures['late_acks'] == 5
        assert figures['dropped_inputs'] == int(final['dropped_inputs'])
        assert figures['timeouts'] == 7


def test_an_unreadable_bag_is_a_result(tmp_path: Path) -> None:
    figures = _bag_figures(tmp_path / 'missing', 20)
    assert figures['missed_samples'] is None and 'bag_error' in figures
