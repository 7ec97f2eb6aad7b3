# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""The controller node's side of the backup PI (controller parameter ``backup.enabled``).

The controller node hosts a :class:`gpc_ros.supervision.supervised.SupervisedController` (built by
:func:`gpc_ros.supervision.backup.supervised_controller`); its dynamic parameter ``active``
switches
between the adaptive controller and the backup PI, set by the supervisor node through the
controller's parameter service (a real parameter change on ``/parameter_events``).
:class:`BackupLink` publishes with every sample's ack the report the supervisor needs for the
return to adaptive control (``controller/supervised``,
:data:`gpc_ros.supervision.backup.SUPERVISED_LABELS`)
and logs every switch at the first sample it takes effect.
"""

from __future__ import annotations

import math
from typing import Any

from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from gpc_ros.nodes.messages import create_sample_publisher, float_array
from gpc_ros.supervision.backup import ModelReport, report_parts

TOPIC = 'controller/supervised'


class BackupLink:
    """Publish the supervised controller's model report; log its switches."""

    def __init__(self, node: Node, controller: Any) -> None:
        self.node = node
        self.controller = controller
        self.report = ModelReport()
        controller.supervisor = self.report
        self.publisher = create_sample_publisher(node, Float64MultiArray, TOPIC)
        self.publishers = {TOPIC: self.publisher}
        """For the controller's :class:`gpc_ros.nodes.gates.ReadyGate`."""
        self._active = controller.active
        self._switches = 0
        self._u = math.nan

    def publish(self, t: int) -> None:
        """Publish sample ``t``'s report (call it with every ack of ``t``)."""
        u = float(self.controller.runtime.u)
        switches = self.controller.switches
        for _, active in switches[self._switches :]:
            what = 'the backup PI' if active == 'backup' else 'the adaptive controller'
            self.node.get_logger().warning(
                f'sample {t}: active {self._active} -> {active}: {what} gave u = {u:.6g} after '
                f'{self._u:.6g} (restart from the {self.controller.start_from} output); the '
                'reason is on supervisor/decision'
            )
            self._active = active
        self._switches = len(switches)
        self._u = u
        parts = report_parts(self.report, self.controller.active)
        self.publisher.publish(float_array(parts))


def backup_link(node: Node, controller: Any, enabled: bool) -> BackupLink | None:
    """A :class:`BackupLink` for ``controller`` when the backup PI is enabled, else None."""
    return BackupLink(node, controller) if enabled else None
