# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""Plant node: the process simulator, owner of time (``/clock``) and driver of the lock step.

Parameters: ``plant`` (read-only: ``A`` .. ``F``, ``C_time_varying``, ``stirred_tank``,
``tanks``), the plant's config fields (those with a setter on the plant, such as
``inlet_flow_cm3_s`` or ``input_disturbance``, are dynamic; the rest read-only), and
``lockstep.*`` (:class:`gpc_ros.nodes.lockstep.LockstepConfig`).

Per sample ``t`` it publishes ``/clock`` = t Ts, ``y`` (y(t)), ``u_applied`` (u applied over
the last sample, u_applied(t-1)), ``plant/signals`` (Float64MultiArray, one dimension per
signal name), ``plant/true_model`` (linear plants: the exact model of the step from t, the
``model`` layout) and ``plant/d_u``, ``plant/d_y`` (linear plants), then waits for ``u(t)``
(stamped by ``controller/done``) and the acks before stepping. A missing ``u`` is held and
reported on ``/diagnostics``.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from std_msgs.msg import Float64, Float64MultiArray

from gpc_ros.nodes.common import run_node
from gpc_ros.nodes.lockstep import (
    LockstepConfig,
    LockstepPlantDriver,
    create_sample_publisher,
    float_array,
)
from gpc_ros.nodes.params import ConfigParameters
from gpc_ros.stack import (
    PLANT_NAMES,
    default_plant,
    live_fields,
    make_live_plant,
    node_metadata,
    true_model_parts,
)


class PlantNode(Node):
    """The plant of the stack behind the lock-step driver."""

    def __init__(self) -> None:
        super().__init__('plant')
        name = self.declare_parameter(
            'plant',
            'stirred_tank',
            ParameterDescriptor(
                description=f'plant model: {", ".join(PLANT_NAMES)}', read_only=True
            ),
        ).value
        base = default_plant(name)
        self.params = ConfigParameters(
            self,
            base.config,
            metadata=node_metadata('plant', base.config, live=live_fields(base)),
            on_change=self._retune,
        )
        self.plant = make_live_plant(name, self.params.config)
        self.lockstep = ConfigParameters(
            self,
            LockstepConfig(
                sample_time_s=self.plant.sample_time_s,
                input_stamps=('u:controller/done',),
                ack_topics=('scenario/done',),
            ),
            prefix='lockstep.',
        )
        self.sample = self.plant.reset()
        self.y_pub = create_sample_publisher(self, Float64, 'y')
        self.u_pub = create_sample_publisher(self, Float64, 'u_applied')
        self.signals_pub = create_sample_publisher(self, Float64MultiArray, 'plant/signals')
        self.model_pub = (
            create_sample_publisher(self, Float64MultiArray, 'plant/true_model')
            if self.plant.has_true_model
            else None
        )
        self.disturbance_pubs = (
            {
                'd_u': create_sample_publisher(self, Float64, 'plant/d_u'),
                'd_y': create_sample_publisher(self, Float64, 'plant/d_y'),
            }
            if 'input_disturbance' in self.plant.live
            else {}
        )
        self.driver = LockstepPlantDriver(
            self,
            self.lockstep.config,
            publish_outputs=self._publish,
            apply_inputs=self._apply,
            initial_inputs={'u': self.sample.u_applied},
        )
        self.driver.publishers.update({'y': self.y_pub, 'u_applied': self.u_pub})
        if self.model_pub is not None:
            self.driver.publishers['plant/true_model'] = self.model_pub

    def _retune(self, config: object) -> None:
        self.plant.retune(config)

    def _publish(self, t: int) -> None:
        sample = self.sample
        self.y_pub.publish(Float64(data=sample.y))
        self.u_pub.publish(Float64(data=sample.u_applied))
        self.signals_pub.publish(float_array([(k, [v]) for k, v in sample.signals.items()]))
        if self.model_pub is not None:
            self.model_pub.publish(float_array(true_model_parts(*self.plant.true_model(t))))
        for key, pub in self.disturbance_pubs.items():
            pub.publish(Float64(data=float(sample.signals.get(key, 0.0))))

    def _apply(self, t: int, inputs: Mapping[str, float]) -> None:
        self.sample = self.plant.step(inputs['u'])


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``plant_node``: ``plant_node --ros-args --params-file params/x.yaml``."""
    return run_node(PlantNode, sys.argv if args is None else args)


if __name__ == '__main__':
    sys.exit(main())
