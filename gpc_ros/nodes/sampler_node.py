# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""Sampler node: the stack's side of an outside plant (``plant: external``), named ``plant``.

The outside plant's whole contract is ``y`` (std_msgs/Float64, any rate, at least once per
sample time), ``u`` (Float64, applied when it arrives) and optionally ``u_applied`` (Float64,
what the actuator really held); see docs/outside-plant.md. This node stands in for the
simulated plant of the lock-step protocol, so every other node works unchanged: it is the
lock-step driver in real-time mode (:class:`gpc_ros.nodes.lockstep.LockstepPlantDriver`), on a
wall-clock timer of period Ts. At each sample instant t Ts it

1. takes the newest ``y`` received and its age
   (:func:`gpc_ros.scenario.outside_plant.take_sample`): older than ``max_age_s`` (default
   1.5 Ts), or none yet, the sample is missed and goes out as NaN (u held, the model unchanged,
   the supervisor not fed: the blocks' guards); a fresh one passes the measurement chain
   (``fault.*``, ``screen.*``, as on the simulated plant);
2. publishes ``/clock`` = t Ts, ``sample/y`` (y(t)), ``sample/u_applied`` (u_applied(t-1): the
   plant's own ``u_applied`` when fresh, else the u(t-1) the stack sent) and ``plant/signals``
   (``y``, ``y_age_s``, ``missed``, ``u_applied``, ``wall_s``: the sample instant on the wall
   clock, s since sample 0, times ``realtime_scale``; a tick the timer skipped, the stack
   stalled, shows as a step of more than Ts): the lock-step topics ``y`` and ``u_applied``
   of the other nodes, which the launcher remaps to ``sample/y`` and ``sample/u_applied``;
3. the controller answers ``u(t)`` at once; the outside plant reads it directly from ``u``.

Reported on ``/diagnostics`` (``plant: sampler``): a run of missed samples once when it starts
(WARN, keys ``sample``, ``age_s``) and once when it ends (OK, keys ``sample``, ``missed``), the
outside plant's ``y`` publisher missing at start-up (WARN, every 5 s, and in the log), and the
final statistics (``missed_samples``, ``missed_runs``, ``y_age_max_s``). The plant's topics are
read best effort (so either QoS of the plant's writers matches); a restarted plant process is
read again as soon as its first ``y`` comes.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence

from diagnostic_msgs.msg import DiagnosticStatus  # type: ignore[import-untyped]
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, Float64MultiArray, UInt64

from gpc_ros.nodes.common import run_node
from gpc_ros.nodes.lockstep import LockstepConfig, LockstepPlantDriver
from gpc_ros.nodes.messages import create_sample_publisher, float_array
from gpc_ros.nodes.params import ConfigParameters
from gpc_ros.nodes.qos import PLANT_SAMPLE_TOPIC, plant_sample_qos
from gpc_ros.scenario.outside_plant import (
    PLANT_TOPICS,
    SAMPLED_PREFIX,
    MissedSamples,
    Reading,
    SamplerConfig,
    not_ready_for_sample_0,
    take_sample,
)
from gpc_ros.supervision.screen import (
    MeasurementChain,
    MeasurementConfig,
    ScreenConfig,
    SensorFault,
)

WAIT_REPORT_S = 5.0
"""How often a missing ``y`` publisher is reported at start-up."""


def plant_qos() -> QoSProfile:
    """The outside plant's topics as read here: best effort (matches a reliable or a best-effort
    writer), the newest few."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT
    )


class SamplerDriver(LockstepPlantDriver):
    """The lock-step driver whose sample 0 also waits for the outside plant's first ``y``."""

    plant_missing: Callable[[], list[str]] = list

    def _missing_peers(self) -> list[str]:
        return [*super()._missing_peers(), *self.plant_missing()]


class SamplerNode(Node):
    """Samples an outside plant on the wall clock for the lock-step stack."""

    def __init__(self) -> None:
        super().__init__('plant')
        name = self.declare_parameter(
            'plant',
            'external',
            ParameterDescriptor(description="'external': an outside plant", read_only=True),
        ).value
        if name != 'external':
            msg = f"plant: the sampler node serves plant 'external', got {name!r}"
            raise ValueError(msg)
        self.config = ConfigParameters(self, SamplerConfig(), on_change=self._retune).config
        fault = ConfigParameters(self, SensorFault(), prefix='fault.', on_change=self._set_fault)
        screen = ConfigParameters(
            self, ScreenConfig(), prefix='screen.', on_change=self._retune_screen
        )
        self.chain = MeasurementChain(MeasurementConfig(fault=fault.config, screen=screen.config))
        lockstep = ConfigParameters(
            self,
            LockstepConfig(
                mode='realtime',
                sample_time_s=self.config.sample_time_s,
                input_stamps=('u:controller/done',),
                ack_topics=('scenario/done',),
            ),
            prefix='lockstep.',
        ).config
        # the handshake counts the readers of the scenario's lock-step setpoint
        waits = tuple(
            SAMPLED_PREFIX + entry if entry.startswith('setpoint:') else entry
            for entry in lockstep.wait_for_subscribers
        )
        lockstep = dataclasses.replace(lockstep, wait_for_subscribers=waits)
        if lockstep.mode != 'realtime':
            msg = (
                f"lockstep.mode: an outside plant runs on the wall clock ('realtime'), got "
                f'{lockstep.mode!r}'
            )
            raise ValueError(msg)
        if lockstep.sample_time_s != self.config.sample_time_s:
            msg = (
                f'lockstep.sample_time_s = {lockstep.sample_time_s!r} differs from '
                f'sample_time_s = {self.config.sample_time_s!r}'
            )
            raise ValueError(msg)
        self.scale = lockstep.realtime_scale
        """A simulated plant run faster than real time: the sample period (and the age
        limit) on the wall clock are Ts / scale."""
        self.readings: dict[str, Reading] = {}
        self.writers_seen: dict[str, int] = {}
        for topic in PLANT_TOPICS:
            self.create_subscription(Float64, topic, self._receiver(topic), plant_qos())
        self.y_pub = create_sample_publisher(self, Float64, SAMPLED_PREFIX + 'y')
        self.u_pub = create_sample_publisher(self, Float64, SAMPLED_PREFIX + 'u_applied')
        self.signals_pub = create_sample_publisher(self, Float64MultiArray, 'plant/signals')
        self.sample_pub = self.create_publisher(UInt64, PLANT_SAMPLE_TOPIC, plant_sample_qos())
        self.sample_pub.publish(UInt64(data=0))
        self.missed = MissedSamples()
        self.age_max_s = 0.0
        self.u_sent = 0.0
        """u(t-1): the last u the stack sent (held when the controller's u is late)."""
        self.first_sample_s = math.nan
        """When sample 0 was taken (monotonic s)."""
        self.driver = SamplerDriver(
            self,
            lockstep,
            publish_outputs=self._publish,
            apply_inputs=self._apply,
            initial_inputs={'u': 0.0},
        )
        self.driver.plant_missing = self._plant_missing
        # the handshake names the lock-step topics (y, u_applied) the other nodes read
        self.driver.publishers.update({'y': self.y_pub, 'u_applied': self.u_pub})
        self._started = time.monotonic()
        self._last_wait_report = -math.inf
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._wait_timer = self.create_timer(0.5, self._check_plant, clock=steady)
        self.get_logger().info(
            f'sampling the outside plant every {self.config.sample_time_s / self.scale:.4g} s: '
            f'reads y (and u_applied if published), the controller publishes u; stale after '
            f'{self.age_limit_s:.3g} s'
        )

    # -- the outside plant ------------------------------------------------------------------
    def _receiver(self, topic: str):  # type: ignore[no-untyped-def]
        def receive(msg: Float64) -> None:
            self.readings[topic] = Reading(float(msg.data), time.monotonic())

        return receive

    def _plant_missing(self) -> list[str]:
        what = not_ready_for_sample_0(self.readings.get('y'), time.monotonic(), self.age_limit_s)
        return [what] if what else []

    def _check_plant(self) -> None:
        """Start-up: say which of the plant's topics has no publisher, and for how long."""
        waited = time.monotonic() - self._started
        if 'y' in self.readings and self.count_publishers('y'):
            self._wait_timer.cancel()
            self.get_logger().info(f'outside plant: first y after {waited:.1f} s')
            return
        if waited - self._last_wait_report < WAIT_REPORT_S or waited < 2.0:
            return
        self._last_wait_report = waited
        what = 'no publisher of y' if not self.count_publishers('y') else 'no y received'
        msg = f'waiting for the outside plant: {what} for {waited:.0f} s (sample 0 waits for it)'
        self.get_logger().warning(msg)
        self.driver.report(
            DiagnosticStatus.WARN, msg, {'topic': 'y', 'waited_s': f'{waited:.1f}'}, name='sampler'
        )

    # -- parameters -------------------------------------------------------------------------
    @property
    def age_limit_s(self) -> float:
        """The wall-clock age beyond which a ``y`` is stale."""
        return self.config.age_limit_s / self.scale

    def _retune(self, config: SamplerConfig) -> None:
        self.config = config

    def _set_fault(self, config: SensorFault) -> None:
        self.chain.set_fault(config)

    def _retune_screen(self, config: ScreenConfig) -> None:
        self.chain.retune_screen(config)

    # -- one sample -------------------------------------------------------------------------
    def _publish(self, t: int) -> None:
        now = time.monotonic()
        if t == 0:
            self.first_sample_s = now
        wall_s = (now - self.first_sample_s) * self.scale
        raw, age = take_sample(self.readings.get('y'), now, self.age_limit_s)
        fresh = age <= self.age_limit_s
        y = raw
        if fresh:
            m = self.chain.measure(raw)
            y = m.y
            if m.event:
                self._report_measurement(t, m.raw, m.ok, m.reason)
            self.age_max_s = max(self.age_max_s, age)
        event = self.missed.observe(t, fresh, age)
        if event is not None:
            self._report_miss(event.ended, event.sample, event.count, event.age_s)
        u_applied = self.u_sent
        own = self.readings.get('u_applied')
        if own is not None and own.age_s(now) <= self.age_limit_s:
            u_applied = own.value
        self.y_pub.publish(Float64(data=y))
        self.u_pub.publish(Float64(data=u_applied))
        signals = {
            'y': y,
            'y_age_s': age,
            'missed': float(not fresh),
            'u_applied': u_applied,
            'wall_s': wall_s,
        }
        self.signals_pub.publish(float_array([(k, [v]) for k, v in signals.items()]))
        self.driver.extra_stats.update(
            missed_samples=str(self.missed.total),
            missed_runs=str(self.missed.runs),
            y_age_max_s=repr(self.age_max_s),
            measurements_rejected=str(self.chain.rejected),
        )

    def _apply(self, t: int, inputs: Mapping[str, float]) -> None:
        self.u_sent = inputs['u']

    # -- reporting --------------------------------------------------------------------------
    def _report_miss(self, ended: bool, sample: int, count: int, age_s: float) -> None:
        if ended:
            msg = f'sample {sample}: y fresh again after {count} missed samples'
            level, values = DiagnosticStatus.OK, {'sample': str(sample), 'missed': str(count)}
            self.get_logger().info(msg)
        else:
            old = 'no y received yet' if math.isinf(age_s) else f'newest y {age_s:.3f} s old'
            msg = (
                f'sample {sample}: missed ({old}, limit {self.age_limit_s:.3g} s); u held '
                'until a fresh y comes'
            )
            level, values = DiagnosticStatus.WARN, {'sample': str(sample), 'age_s': repr(age_s)}
            self.get_logger().warning(msg)
        self.driver.report(level, msg, values, name='sampler')

    def _report_measurement(self, t: int, raw: float, ok: bool, reason: str) -> None:
        msg = f'sample {t}: reading {raw!r}'
        msg += f': rejected, {reason}; y published as NaN' if not ok else ''
        self.driver.report(
            DiagnosticStatus.WARN,
            msg,
            {'sample': str(t), 'y_raw': repr(raw), 'reason': reason, 'rejected': str(not ok)},
            name='measurement',
        )


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``sampler`` (``plant: external``)."""
    return run_node(SamplerNode, sys.argv if args is None else args)


if __name__ == '__main__':
    sys.exit(main())
