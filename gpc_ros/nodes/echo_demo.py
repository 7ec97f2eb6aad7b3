# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""A toy two-process loop that demonstrates (and benchmarks) the lock-step protocol.

Plant ``y(t+1) = a y(t) + b u(t)``, controller ``u(t) = gain (w - y(t))``. The toy cores below
are the numerics; the two node classes are written the way the real node files are: declare
parameters, build the core, then publishers, subscriptions and the driver.

Run (each in its own shell, same ``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``)::

    python -m gpc_ros.nodes.echo_demo controller
    python -m gpc_ros.nodes.echo_demo plant --ros-args -p lockstep.max_samples:=2000 \\
        -p "lockstep.wait_for_nodes:=[echo_controller]"

The plant reports the rate on ``/diagnostics`` and in its log when ``max_samples`` is reached.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from rclpy.node import Node
from std_msgs.msg import Float64

from gpc_ros.nodes.collectors import SampleCollector
from gpc_ros.nodes.common import run_node
from gpc_ros.nodes.lockstep import LockstepConfig, LockstepPlantDriver
from gpc_ros.nodes.messages import create_sample_publisher
from gpc_ros.nodes.params import ConfigParameters


@dataclass(frozen=True, slots=True)
class EchoPlantConfig:
    """First-order toy plant ``y(t+1) = a y(t) + b u(t)``."""

    a: float = field(default=0.9, metadata={'doc': 'pole', 'range': (-1.0, 1.0)})
    b: float = field(default=0.1, metadata={'doc': 'input gain'})
    y0: float = field(default=0.0, metadata={'doc': 'initial output', 'read_only': True})


class EchoPlant:
    """The toy plant core (same role as :class:`gpc_ros.core.contracts.Plant`)."""

    def __init__(self, config: EchoPlantConfig) -> None:
        self.config = config
        self.y = config.y0

    def retune(self, config: EchoPlantConfig) -> None:
        self.config = config

    def step(self, u: float) -> float:
        self.y = self.config.a * self.y + self.config.b * u  # y(t+1) = a y(t) + b u(t)
        return self.y


@dataclass(frozen=True, slots=True)
class EchoControllerConfig:
    """Proportional toy controller ``u = gain (w - y)``."""

    setpoint: float = field(default=1.0, metadata={'doc': 'w', 'range': (-100.0, 100.0)})
    gain: float = field(default=1.0, metadata={'doc': 'proportional gain'})

    def __post_init__(self) -> None:
        if not self.gain > 0.0:
            msg = f'gain: must be positive, got {self.gain!r}'
            raise ValueError(msg)


class EchoController:
    """The toy controller core."""

    def __init__(self, config: EchoControllerConfig) -> None:
        self.config = config

    def retune(self, config: EchoControllerConfig) -> None:
        self.config = config

    def step(self, y: float) -> float:
        return self.config.gain * (self.config.setpoint - y)  # u(t) = K (w - y(t))


def simulate(
    samples: int, plant: EchoPlantConfig, controller: EchoControllerConfig
) -> tuple[list[float], list[float]]:
    """The same loop in-process: ``y(0..samples)`` and ``u(0..samples-1)``."""
    plant_core, controller_core = EchoPlant(plant), EchoController(controller)
    ys, us = [plant_core.y], []
    for _ in range(samples):
        us.append(controller_core.step(ys[-1]))
        ys.append(plant_core.step(us[-1]))
    return ys, us


class EchoPlantNode(Node):
    """Publishes ``y`` for every sample; steps when ``u`` of that sample arrived."""

    def __init__(self) -> None:
        super().__init__('echo_plant')
        self.params = ConfigParameters(self, EchoPlantConfig(), on_change=self._retune)
        self.lockstep = ConfigParameters(
            self, LockstepConfig(sample_time_s=0.1), prefix='lockstep.'
        )
        self.plant = EchoPlant(self.params.config)
        self.y_pub = create_sample_publisher(self, Float64, 'y')
        self.driver = LockstepPlantDriver(
            self,
            self.lockstep.config,
            publish_outputs=self._publish,
            apply_inputs=self._apply,
        )

    def _retune(self, config: EchoPlantConfig) -> None:
        self.plant.retune(config)

    def _publish(self, t: int) -> None:
        self.y_pub.publish(Float64(data=self.plant.y))

    def _apply(self, t: int, inputs: Mapping[str, float]) -> None:
        self.plant.step(inputs['u'])


class EchoControllerNode(Node):
    """Answers every ``y`` with one ``u``."""

    def __init__(self) -> None:
        super().__init__('echo_controller')
        self.params = ConfigParameters(self, EchoControllerConfig(), on_change=self._retune)
        self.controller = EchoController(self.params.config)
        self.u_pub = create_sample_publisher(self, Float64, 'u')
        self.inputs = SampleCollector(self, {'y': Float64}, self._on_sample)

    def _retune(self, config: EchoControllerConfig) -> None:
        self.controller.retune(config)

    def _on_sample(self, t: int, values: dict[str, float]) -> None:
        self.u_pub.publish(Float64(data=self.controller.step(values['y'])))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m gpc_ros.nodes.echo_demo plant|controller [--ros-args ...]``."""
    args = list(sys.argv[1:] if argv is None else argv)
    roles = {'plant': EchoPlantNode, 'controller': EchoControllerNode}
    if not args or args[0] not in roles:
        print('usage: python -m gpc_ros.nodes.echo_demo plant|controller [--ros-args ...]')
        return 2
    return run_node(roles[args[0]], ['echo_demo', *args[1:]])


if __name__ == '__main__':
    sys.exit(main())
