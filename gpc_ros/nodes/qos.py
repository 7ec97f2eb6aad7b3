# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""The lock-step topics' QoS and subscriptions: :func:`lockstep_qos` (reliable, keep last
``LOCKSTEP_DEPTH``), the plant-sample and diagnostics profiles, the lock-step modes, and a
subscription that passes the message info (the publication sequence number) on.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

LOCKSTEP_DEPTH = 1000
"""Messages kept per topic: the in-flight samples plus what a late subscriber may replay."""

MODES = ('lockstep', 'realtime')

PLANT_SAMPLE_TOPIC = 'plant/sample'
"""UInt64, data = t0: published once by each plant incarnation, with its first sample t0
(sequence number 1 of its other writers), transient local, so a node that joins later gets it
too: the index base of the plant's unstamped topics (see :class:`IndexedCollector`)."""


def plant_sample_qos() -> QoSProfile:
    """:data:`PLANT_SAMPLE_TOPIC`'s QoS: reliable, transient local, the last message only."""
    return lockstep_qos(1, durable=True)


def lockstep_qos(depth: int = LOCKSTEP_DEPTH, *, durable: bool = False) -> QoSProfile:
    """Reliable, keep-last ``depth``, volatile: the QoS of every per-sample topic.

    Volatile, so a node restarted mid-run gets only new samples (no replay of up to ``depth``
    old ones); the plant's start-up handshake (``wait_for_subscribers``) makes sure nobody
    misses sample 0. ``durable=True`` gives transient local (``/diagnostics``).
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE,
    )


def diagnostics_qos() -> QoSProfile:
    """``/diagnostics``: transient local, so a late observer still sees the final statistics."""
    return lockstep_qos(100, durable=True)


def subscribe_with_info(
    node: Node,
    msg_type: type,
    topic: str,
    callback: Callable[[Any, Any], None],
    qos: QoSProfile,
) -> Any:
    """``node.create_subscription`` of a ``callback(msg, info)`` (``info``: the message info
    dict, ``publication_sequence_number``, ``source_timestamp``, ...), under any executor.

    rclpy's Python executors call ``callback(msg, info)``; its ``EventsExecutor`` (rclpy 7.1.6)
    passes the ``(msg, info)`` tuple as one argument. The wrapper takes both forms.
    """

    def receive(*args: Any) -> None:
        msg, info = args if len(args) == 2 else args[0]
        callback(msg, info)

    sub = node.create_subscription(msg_type, topic, receive, qos)
    # receive(*args) also binds a single argument, which would make rclpy pass the message only.
    sub._callback_type = Subscription.CallbackType.WithMessageInfo
    return sub
