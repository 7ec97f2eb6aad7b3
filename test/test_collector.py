"""How :class:`gpc_ros.nodes.collectors.IndexedCollector` indexes the plant's unstamped topics
(``y``, ``u_applied``): by the writer's sequence number from the base its ``plant/sample``
message gives, across a plant restart and for a node that joins late, whatever the order in
which the topics' messages interleave (DDS orders each writer's messages only)."""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip('rclpy', reason='rclpy (ROS 2 Jazzy wheels) is not installed')

from ros_helpers import FakeNode
from std_msgs.msg import Float64, UInt64

from gpc_ros.nodes.collectors import IndexedCollector
from gpc_ros.nodes.qos import PLANT_SAMPLE_TOPIC

Message = tuple[str, int, Any]
"""(topic, publication sequence number, message)"""


def incarnation(first: int, last: int) -> list[list[Message]]:
    """One plant node's writers from sample ``first`` to ``last``: per writer, its messages in
    order (sequence numbers from 1); ``plant/sample`` once, with ``first``."""
    samples = range(first, last + 1)
    return [
        [(PLANT_SAMPLE_TOPIC, 1, UInt64(data=first))],
        [('y', k + 1, Float64(data=float(t))) for k, t in enumerate(samples)],
        [('u_applied', k + 1, Float64(data=-float(t))) for k, t in enumerate(samples)],
    ]


@st.composite
def interleaved(draw: st.DrawFn, writers: list[list[Message]]) -> list[Message]:
    """The writers' messages merged in an order drawn at random, each writer's kept."""
    queues = [list(w) for w in writers if w]
    out: list[Message] = []
    while queues:
        queue = queues[draw(st.integers(0, len(queues) - 1))]
        out.append(queue.pop(0))
        queues = [q for q in queues if q]
    return out


def collect(messages: list[Message]) -> list[tuple[int, float, float]]:
    node = FakeNode()
    got: list[tuple[int, float, float]] = []
    IndexedCollector(
        node,  # type: ignore[arg-type]
        {'y': Float64, 'u_applied': Float64},
        lambda t, v: got.append((t, v['y'], v['u_applied'])),
    )
    for topic, seq, msg in messages:
        node.callbacks[topic](msg, {'publication_sequence_number': seq, 'source_timestamp': 0})
    return got


@settings(max_examples=200, deadline=None)
@given(data=st.data(), stop=st.integers(1, 8), lost=st.integers(0, 2), more=st.integers(1, 8))
def test_a_restarted_plant_is_indexed_from_its_first_sample(
    data: st.DataObject, stop: int, lost: int, more: int
) -> None:
    # the first node publishes samples 0..stop-1, the restarted one resumes at stop + lost
    # (a sample it had published is lost with the dead node; the journal resumes after it)
    resume = stop + lost
    first = data.draw(interleaved(incarnation(0, stop - 1)))
    second = data.draw(interleaved(incarnation(resume, resume + more - 1)))
    got = collect(first + second)
    expected = [*range(stop), *range(resume, resume + more)]
    assert got == [(t, float(t), -float(t)) for t in expected]


@settings(max_examples=200, deadline=None)
@given(data=st.data(), start=st.integers(0, 5), missed=st.integers(1, 6), more=st.integers(1, 6))
def test_a_node_that_joins_late_takes_the_samples_it_sees(
    data: st.DataObject, start: int, missed: int, more: int
) -> None:
    # a plant from sample ``start`` (0, or a restarted one); the node joins after ``missed`` of
    # its samples and gets plant/sample from the writer's history (transient local)
    plant_sample, y, u = incarnation(start, start + missed + more - 1)
    writers = [plant_sample, y[missed:], u[missed:]]
    got = collect(data.draw(interleaved(writers)))
    expected = range(start + missed, start + missed + more)
    assert got == [(t, float(t), -float(t)) for t in expected]


def test_messages_waiting_for_a_base_that_does_not_come_are_bounded() -> None:
    # A node joins late (sequence numbers from 6) and plant/sample does not come for a while:
    # it keeps the newest ``depth`` messages per topic, counts the rest as discarded, and
    # places what it kept once plant/sample arrives.
    node = FakeNode()
    got: list[int] = []
    depth, n = 10, 25
    collector = IndexedCollector(
        node,  # type: ignore[arg-type]
        {'y': Float64, 'u_applied': Float64},
        lambda t, v: got.append(t),
        depth=depth,
    )
    info = {'source_timestamp': 0}
    for k in range(6, 6 + n):
        for topic in ('y', 'u_applied'):
            msg = Float64(data=float(k))
            node.callbacks[topic](msg, {**info, 'publication_sequence_number': k})
    assert len(collector._unplaced) == 2 * depth
    assert collector.discarded == 2 * (n - depth)
    assert got == []
    plant_sample = node.callbacks[PLANT_SAMPLE_TOPIC]
    plant_sample(UInt64(data=100), {**info, 'publication_sequence_number': 1})
    # base 100 at sequence number 1: the kept sequence numbers 21..30 are samples 120..129
    assert got == list(range(100 + 6 + n - depth - 1, 100 + 6 + n - 1))


def test_stamped_values_whose_ack_does_not_come_are_bounded() -> None:
    node = FakeNode()
    got: list[int] = []
    collector = IndexedCollector(
        node,  # type: ignore[arg-type]
        {'setpoint': Float64},
        lambda t, v: got.append(t),
        stamps={'setpoint': 'scenario/done'},
        depth=10,
    )
    info = {'source_timestamp': 0}
    for k in range(1, 31):  # the ack writer died: its acks never come
        node.callbacks['setpoint'](Float64(data=1.0), {**info, 'publication_sequence_number': k})
    assert len(collector._by_seq['setpoint']) == 10
    assert collector.discarded == 20
    # the ack of the newest kept value still pairs with it
    node.callbacks['scenario/done'](UInt64(data=7), {**info, 'publication_sequence_number': 30})
    assert got == [7]


@pytest.mark.parametrize('ack_first', [True, False])
def test_a_restarted_stamped_writer_pairs_its_first_value_with_its_first_ack(
    ack_first: bool,
) -> None:
    # The controller (u, stamped by controller/done) answers samples 0..4, dies with the ack of
    # sample 5 unpaired, restarts and answers sample 8 first: whichever of its two writers'
    # first messages comes first, sample 8 is taken; the stale ack does not pair.
    node = FakeNode()
    got: list[tuple[int, float]] = []
    IndexedCollector(
        node,  # type: ignore[arg-type]
        {'u': Float64},
        lambda t, v: got.append((t, v['u'])),
        stamps={'u': 'controller/done'},
    )

    def send(topic: str, seq: int, msg: Any) -> None:
        node.callbacks[topic](msg, {'publication_sequence_number': seq, 'source_timestamp': 0})

    for t in range(5):
        send('controller/done', t + 1, UInt64(data=t))
        send('u', t + 1, Float64(data=float(t)))
    send('controller/done', 6, UInt64(data=5))  # its u was lost with the node
    first = [('controller/done', 1, UInt64(data=8)), ('u', 1, Float64(data=80.0))]
    for message in first if ack_first else first[::-1]:
        send(*message)
    send('controller/done', 2, UInt64(data=9))
    send('u', 2, Float64(data=90.0))
    assert got == [(t, float(t)) for t in range(5)] + [(8, 80.0), (9, 90.0)]
