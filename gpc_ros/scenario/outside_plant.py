"""Sampling an outside plant: the stack's sample boundary on the wall clock (ROS-free).

An outside plant publishes ``y`` at any rate and applies ``u`` when it arrives; the stack owns
the sampling, as a digital controller does. At each sample instant t Ts the sampler takes the
newest ``y`` received and its age. A sample whose newest ``y`` is older than ``max_age_s``
(default 1.5 Ts; or that has none yet) is *missed*: it goes to the stack as NaN, which holds u,
leaves the model unchanged and feeds nothing to the supervisor (the blocks' guards against a
non-finite y).
:class:`MissedSamples` turns the per-sample verdicts into one event when a run of missed samples
starts and one when it ends, with how many samples it lasted.

``u_applied(t-1)``, what the actuator held over the last sample, is the plant's own
``u_applied`` when it publishes one (newer than ``max_age_s``), else the ``u(t-1)`` the stack
sent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

PLANT_TOPICS = ('y', 'u_applied')
"""The outside plant's topics the sampler reads."""
OPERATOR_TOPIC = 'setpoint'
"""The operator's setpoint (Float64, any publisher), read by the scenario node."""
SAMPLED_PREFIX = 'sample/'
"""The stack's own per-sample topics of those names: ``sample/y``, ``sample/u_applied`` (the
sampler's), ``sample/setpoint`` (the scenario's)."""
REMAPS = tuple(f'{t}:={SAMPLED_PREFIX}{t}' for t in (*PLANT_TOPICS, OPERATOR_TOPIC))
"""The remap rules of the estimator, controller and supervisor of an outside-plant run."""
REMAPPED_NODES = ('estimator', 'controller', 'supervisor')
"""The nodes that read the sampled topics under their lock-step names."""
OUTSIDE_SIM_NODE = 'outside_plant'
"""The node name of a simulated plant run as an outside plant (the outside-sim node), which
takes the scenario's plant events (``'TIME plant PARAM VALUE'``) in an outside-plant run (the
scenario's ``plant_node``)."""


DEFAULT_AGE_LIMIT = 1.5
"""``max_age_s`` 0: a ``y`` older than this many sample times misses the sample."""


@dataclass(frozen=True, slots=True)
class SamplerConfig:
    """The sampler's settings (the ``plant`` node's parameters with ``plant: external``)."""

    sample_time_s: float = field(
        default=1.0, metadata={'doc': 'sample time Ts of the stack', 'read_only': True}
    )
    max_age_s: float = field(
        default=0.0,
        metadata={
            'doc': 'a sample is missed when its newest y is older than this, s (0: 1.5 Ts, so '
            'a plant that publishes once per sample time, with jitter, is never stale)'
        },
    )

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sample_time_s) and self.sample_time_s > 0.0):
            msg = f'sample_time_s: must be positive and finite, got {self.sample_time_s!r}'
            raise ValueError(msg)
        if not (math.isfinite(self.max_age_s) and self.max_age_s >= 0.0):
            msg = f'max_age_s: must be finite and >= 0, got {self.max_age_s!r}'
            raise ValueError(msg)

    @property
    def age_limit_s(self) -> float:
        """The age beyond which a ``y`` is stale: ``max_age_s``, or 1.5 Ts when it is 0."""
        return self.max_age_s or DEFAULT_AGE_LIMIT * self.sample_time_s


@dataclass(frozen=True, slots=True)
class Reading:
    """The newest value of a topic and when it arrived (monotonic seconds)."""

    value: float
    received_s: float

    def age_s(self, now_s: float) -> float:
        return now_s - self.received_s


def take_sample(reading: Reading | None, now_s: float, age_limit_s: float) -> tuple[float, float]:
    """``(y, age_s)`` of the sample taken at ``now_s``: y is NaN when the newest reading is
    older than ``age_limit_s`` or there is none (age ``inf``)."""
    if reading is None:
        return math.nan, math.inf
    age = reading.age_s(now_s)
    return (reading.value if age <= age_limit_s else math.nan), age


def not_ready_for_sample_0(reading: Reading | None, now_s: float, age_limit_s: float) -> str:
    """What sample 0 still waits for from the outside plant ('' when nothing): a ``y``, and a
    fresh one. The first ``y`` alone is not enough: it can be older than the age limit by the
    time the rest of the stack is up (the plant stalled after it), and sample 0 was then missed
    (once in 41 runs at 10 times real time)."""
    if reading is None:
        return 'a y from the outside plant'
    age = reading.age_s(now_s)
    if age > age_limit_s:
        return f'a fresh y from the outside plant (the newest is {age:.3g} s old)'
    return ''


@dataclass(frozen=True, slots=True)
class MissEvent:
    """The start (``ended=False``) or the end of a run of missed samples."""

    ended: bool
    sample: int
    """The first missed sample (start), or the first sample with a fresh y again (end)."""
    count: int
    """Samples missed in the run (1 at the start)."""
    age_s: float
    """The age of the newest y at that sample (``inf``: none received yet)."""


class MissedSamples:
    """Runs of missed samples: one :class:`MissEvent` when a run starts, one when it ends."""

    def __init__(self) -> None:
        self.total = 0
        """Samples missed so far."""
        self.runs = 0
        """Runs of missed samples so far."""
        self._run = 0

    @property
    def missing(self) -> bool:
        """True while a run of missed samples goes on."""
        return self._run > 0

    def observe(self, sample: int, fresh: bool, age_s: float) -> MissEvent | None:
        """The verdict of ``sample``; the event it starts or ends, if any."""
        if not fresh:
            self.total += 1
            self._run += 1
            if self._run == 1:
                self.runs += 1
                return MissEvent(ended=False, sample=sample, count=1, age_s=age_s)
            return None
        if self._run:
            count, self._run = self._run, 0
            return MissEvent(ended=True, sample=sample, count=count, age_s=age_s)
        return None


EXTERNAL = 'external'
"""The ``plant`` node's ``plant`` value of an outside plant (also: no ``plant`` section)."""


@dataclass(frozen=True, slots=True)
class ExternalPlant:
    """What the stack knows of an outside plant: its sample time, and nothing to simulate.

    It stands where a simulated plant's :class:`gpc_ros.scenario.plant.LivePlant` stands in a
    :class:`gpc_ros.scenario.stack.Stack` (``name``, ``sample_time_s``, ``has_true_model``,
    ``live``); running it in-process is an error naming the setting.
    """

    config: SamplerConfig
    measurement: object = None
    name: str = EXTERNAL
    has_true_model: bool = False
    live: frozenset[str] = frozenset()

    @property
    def sample_time_s(self) -> float:
        return self.config.sample_time_s

    def reset(self) -> object:
        msg = "plant: 'external' is an outside plant: it runs only on the node stack, in real time"
        raise ValueError(msg)

    step = reset
