# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""Estimator node: recursive estimation of the CARIMA model (thesis 5.1.5, 7.2.3).

Parameters: the :class:`gpc_ros.estimation.config.EstimatorConfig` fields (``na``, ``nb``,
``method``, ``nc`` read-only; ``C_e`` is polynomial text such as ``'(1-0.8q^-1)^2'``).

Per sample ``t`` it takes ``u_applied`` (u_applied(t-1)), ``y`` (y(t)) and ``setpoint`` (w(t))
and publishes ``model`` (layout :data:`gpc_ros.scenario.layouts.MODEL_LABELS`) and the ack
``estimator/done`` (what the controller waits for), then ``prediction_error`` and
``estimator/health`` (:func:`gpc_ros.scenario.layouts.health_parts`).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from rclpy.node import Node
from std_msgs.msg import Float64, Float64MultiArray, UInt64

from gpc_ros.estimation.config import EstimatorConfig
from gpc_ros.estimation.recursive import RecursiveEstimator
from gpc_ros.nodes.collectors import IndexedCollector
from gpc_ros.nodes.common import run_node
from gpc_ros.nodes.gates import HandshakeConfig, ReadyGate
from gpc_ros.nodes.messages import create_sample_publisher, float_array
from gpc_ros.nodes.params import ConfigParameters
from gpc_ros.scenario.layouts import health_parts, model_parts
from gpc_ros.scenario.plant import node_metadata


class EstimatorNode(Node):
    """Answers every sample with one model estimate."""

    def __init__(self) -> None:
        super().__init__('estimator')
        default = EstimatorConfig()
        self.params = ConfigParameters(
            self, default, metadata=node_metadata('estimator', default), on_change=self._retune
        )
        self.estimator = RecursiveEstimator(self.params.config)
        # A node that joins a run in progress (a restart) starts from the initial estimate: its
        # first startup_samples models are published as not accepted, so the controller keeps
        # the last model it accepted while the new estimate converges (the start-up a fresh
        # run gives the estimator with the controller in manual, 7.2.3).
        self.first_sample: int | None = None
        self.warmup_left = 0
        self.model_pub = create_sample_publisher(self, Float64MultiArray, 'model')
        self.error_pub = create_sample_publisher(self, Float64, 'prediction_error')
        self.health_pub = create_sample_publisher(self, Float64MultiArray, 'estimator/health')
        handshake = ConfigParameters(self, HandshakeConfig(), prefix='handshake.').config
        self.inputs = IndexedCollector(
            self,
            {'u_applied': Float64, 'y': Float64, 'setpoint': Float64},
            self._on_sample,
            stamps={'setpoint': 'scenario/done'},  # a restarted scenario stays aligned
        )
        self.gate = ReadyGate(
            self,
            handshake.counts(),
            {'model': self.model_pub},
            self._ready,
            unmatched=self.inputs.unmatched_inputs,
        )

    def _ready(self) -> None:
        self.done_pub = create_sample_publisher(self, UInt64, 'estimator/done')

    def _retune(self, config: EstimatorConfig) -> None:
        self.estimator.retune(config)

    def _on_sample(self, t: int, values: dict[str, Any]) -> None:
        if not hasattr(self, 'done_pub'):  # not matched yet (a restart): skip the sample
            return
        if self.first_sample is None:
            self.first_sample = t
            if t > 0:
                self.warmup_left = self.estimator.config.startup_samples
                self.get_logger().info(
                    f'joined the run at sample {t}: models not accepted for the first '
                    f'{self.warmup_left} samples (startup_samples) while the estimate converges'
                )
        est = self.estimator.update(values['u_applied'], values['y'], setpoint=values['setpoint'])
        if self.warmup_left > 0:
            self.warmup_left -= 1
            est = replace(
                est, accepted=False, reason=f'restarted at sample {self.first_sample}: warming up'
            )
        self.model_pub.publish(float_array(model_parts(est, self.estimator.config)))
        self.done_pub.publish(UInt64(data=t))  # the controller waits for model(t) and this
        self.error_pub.publish(Float64(data=float(est.prediction_error)))
        self.health_pub.publish(float_array(health_parts(est)))
        if not est.accepted:
            self.get_logger().debug(f'sample {t}: estimate rejected: {est.reason}')


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``estimator_node``."""
    return run_node(EstimatorNode, sys.argv if args is None else args)


if __name__ == '__main__':
    sys.exit(main())
