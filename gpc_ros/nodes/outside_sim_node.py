# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""Outside-sim node: a simulated plant behind the outside-plant contract (docs/outside-plant.md).

The thesis' processes as an outside plant would be. The plant is applied ``u`` when it
arrives: a discrete plant step stands for one sample time Ts of the process under a held u, so
each ``u`` received starts the step it is held over, which ends (the plant steps, then
publishes ``y`` and, with ``publish_u_applied``, default true, ``u_applied``: what its actuator
held, after its saturation) half a period T = Ts / ``realtime_scale`` of wall time later; the
stack's next sample instant, half a period after that, finds that ``y``. Without a ``u`` for a
period (the stack stopped or late) the plant steps on its own timer with the held u. Until
the first ``u`` the plant rests at its initial state (``y`` republished each period): the
simulated process starts with the stack, so its k-th step is the lock-step plant's k-th step,
the same realisation of its noise (stepping before, the stirred tank's run was another
realisation than the lock-step run it is compared with, whose IAE spreads 8 % between seeds).
Nothing else: no ``/clock``, no sample index, no acknowledgement. (A plant stepping on a
free-running timer instead races the stack's sample instants: a ``u`` that comes just after the
plant's step waits a whole step, a sample of dead time more, in some runs and not others.)

Parameters: ``plant`` (read-only, a model of
:data:`gpc_ros.scenario.params_files.PLANT_NAMES`), the plant's config fields (as on the plant
node), ``realtime_scale`` (read-only, > 0) and ``publish_u_applied`` (read-only). Node name
``outside_plant``.

The scenario's plant events (``'TIME plant PARAM VALUE'``, an inlet flow step of the stirred
tank) reach it as they reach the plant node in lock step: as parameter sets on those same
parameters (:func:`gpc_ros.nodes.plant_params.declare_plant`), sent by the scenario node to
its ``plant_node``, which ``gpc-ros run`` sets to this node's name in an outside-plant run.
They apply from the plant's next step.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from std_msgs.msg import Float64

from gpc_ros.nodes.common import run_node
from gpc_ros.nodes.plant_params import declare_plant
from gpc_ros.scenario.outside_plant import OUTSIDE_SIM_NODE
from gpc_ros.scenario.plant import make_live_plant


class OutsideSimNode(Node):
    """A simulated plant that speaks only ``y``, ``u`` and ``u_applied``."""

    def __init__(self) -> None:
        super().__init__(OUTSIDE_SIM_NODE)
        name, self.params = declare_plant(self, self._retune)
        self.plant = make_live_plant(name, self.params.config)
        scale = float(
            self.declare_parameter(
                'realtime_scale',
                1.0,
                ParameterDescriptor(
                    description='the plant runs this much faster than real time',
                    read_only=True,
                ),
            ).value
        )
        if not (math.isfinite(scale) and scale > 0.0):
            msg = f'realtime_scale: must be positive and finite, got {scale!r}'
            raise ValueError(msg)
        with_u_applied = self.declare_parameter(
            'publish_u_applied',
            True,
            ParameterDescriptor(description='also publish u_applied', read_only=True),
        ).value
        self.y_pub = self.create_publisher(Float64, 'y', 10)
        self.u_pub = self.create_publisher(Float64, 'u_applied', 10) if with_u_applied else None
        self.create_subscription(Float64, 'u', self._on_u, 10)
        first = self.plant.reset()
        self.u = first.u_applied
        self.latest = first
        """The plant's newest sample (republished each period until the first u)."""
        self.started = False
        """True from the first u on: before it the plant rests at its initial state."""
        self._publish(first)
        period = self.plant.sample_time_s / scale
        self.half_period_s = period / 2.0
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.fallback = self.create_timer(period, self._step, clock=self.steady)
        self.pending: Any = None
        """The one-shot timer of the step a u received has started."""
        self.get_logger().info(f'{name}: a step every {period:.4g} s (Ts / {scale:g})')

    def _retune(self, config: Any) -> None:
        self.plant.retune(config)

    def _on_u(self, msg: Float64) -> None:
        self.started = True
        if math.isfinite(msg.data):
            self.u = float(msg.data)
        # the free-running step is for a period without u, not a period since the last step:
        # with the step half a period after each u, that one came due at the same instant as
        # the step this u starts, and fired first whenever this u was later than the last one
        # (by a millisecond): two steps in one sample
        self.fallback.reset()
        if self.pending is not None:
            self.pending.cancel()
            self.destroy_timer(self.pending)
        self.pending = self.create_timer(self.half_period_s, self._step_once, clock=self.steady)

    def _step_once(self) -> None:
        if self.pending is not None:
            self.pending.cancel()
            self.destroy_timer(self.pending)
            self.pending = None
        self._step()

    def _step(self) -> None:
        self.fallback.reset()  # the free-running step comes a period after this one
        if self.started:
            self.latest = self.plant.step(self.u)
        self._publish(self.latest)

    def _publish(self, sample: Any) -> None:
        self.y_pub.publish(Float64(data=float(sample.y)))
        if self.u_pub is not None:
            self.u_pub.publish(Float64(data=float(sample.u_applied)))


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``outside_sim``."""
    return run_node(OutsideSimNode, sys.argv if args is None else args)


if __name__ == '__main__':
    sys.exit(main())
