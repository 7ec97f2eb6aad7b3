"""The backup PI of the operations supervisor, as the node stack builds and links it.

In-process, :class:`gpc_ros.supervision.supervised.SupervisedController` holds the adaptive
controller and
a backup PI behind one controller contract and switches between them on the settings change
``{'active': 'backup'}`` (thesis 10.1.2.1, proposed there, built here). This module lets the
node stack do the same, ROS-free, so that the controller node and :func:`gpc_ros.scenario.stack.
build_stack` build identical objects from the same parameters:

- :class:`BackupSettings` are the controller's read-only ``backup.*`` parameters (the PI's
  constants and how the switch restarts the newly active controller);
- :func:`supervised_controller` builds the :class:`SupervisedController` of an adaptive
  controller class, its config and those settings (the PI shares the adaptive controller's
  sample time and actuator limits);
- :class:`ModelReport` stands in for the supervisor inside the controller node: the
  supervised controller reports the model of every ``set_model`` and whether its nominal
  closed loop is stable; :func:`report_parts` turns that into the per-sample message
  ``controller/supervised`` (:data:`SUPERVISED_LABELS`) and :func:`apply_report` hands it to
  the supervisor node's :class:`gpc_ros.supervision.supervisor.Supervisor` (``observe_model``),
  exactly
  as the in-process supervised controller does. The supervisor needs it to decide when the
  model is good again (the return to adaptive control).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np

from gpc_ros.control.pid import PIDConfig, PIDController, PIDForm
from gpc_ros.core.poly import Poly
from gpc_ros.supervision.config import Active
from gpc_ros.supervision.supervised import SupervisedController, adaptive_config, supervised_config

__all__ = [
    'SUPERVISED_LABELS',
    'BackupSettings',
    'ModelReport',
    'apply_report',
    'report_parts',
    'supervised_controller',
    'supervised_default',
]

StartFrom = Literal['current', 'mean']

SUPERVISED_LABELS = ('a', 'b', 'design_stable', 'backup')
"""``controller/supervised`` (Float64MultiArray), one message per sample with the ack: ``a``
(a1..a_na) and ``b`` (b0..b_nb) of the last model given to the adaptive controller (empty
before the first), ``design_stable`` (1.0 when the adaptive law's nominal closed loop on that
model is stable, 2.3.4) and ``backup`` (1.0 while the backup PI is the active controller)."""


def _ro(doc: str) -> dict[str, Any]:
    return {'doc': doc, 'read_only': True}


@dataclass(frozen=True, slots=True)
class BackupSettings:
    """The backup PI of the operations supervisor (controller parameters ``backup.*``).

    Attributes
    ----------
    enabled
        Host the adaptive controller and the backup PI behind one contract; the dynamic
        parameter ``active`` (``adaptive`` or ``backup``) selects the one in use.
    K_c, tau_i_s, tau_d_s, form
        The PI(D) constants (:class:`gpc_ros.control.pid.PIDConfig`); sample time and actuator
        limits
        are the adaptive controller's.
    start_from
        ``current``: the exactly bumpless transfer (the newly active controller's first move
        is its own increment from the applied u); ``mean``: restart it at the exponentially
        filtered output (a deliberate step to the mean level when leaving a large oscillation).
    mean_forgetting
        Forgetting factor of that filter, in [0, 1).
    """

    enabled: bool = field(default=False, metadata=_ro('host the backup PI (parameter active)'))
    K_c: float = field(default=1.0, metadata=_ro('backup PI gain K_c'))
    tau_i_s: float = field(default=10.0, metadata=_ro('backup PI integral time, s'))
    tau_d_s: float = field(default=0.0, metadata=_ro('backup PI derivative time, s'))
    form: str = field(
        default='error', metadata=_ro('backup PI form: error, i_on_sp, pi_on_sp, pid_on_sp')
    )
    start_from: str = field(
        default='current',
        metadata=_ro('switch restarts at the current (bumpless) or the mean output'),
    )
    mean_forgetting: float = field(
        default=0.9, metadata=_ro('forgetting factor of the mean output (start_from mean)')
    )

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            msg = f'backup.enabled: must be a bool, got {self.enabled!r}'
            raise ValueError(msg)
        if self.start_from not in get_args(StartFrom):
            msg = f"backup.start_from: must be 'current' or 'mean', got {self.start_from!r}"
            raise ValueError(msg)
        if not (
            isinstance(self.mean_forgetting, int | float) and 0.0 <= self.mean_forgetting < 1.0
        ):
            msg = f'backup.mean_forgetting: must be in [0, 1), got {self.mean_forgetting!r}'
            raise ValueError(msg)
        try:
            self.pid_config(1.0)
        except ValueError as exc:
            msg = f'backup.{exc}'
            raise ValueError(msg) from None

    def pid_config(self, sample_time_s: float, limits: Any = None) -> PIDConfig:
        """The backup PI's :class:`PIDConfig` at the adaptive controller's ``T_s`` and limits."""
        if self.form not in get_args(PIDForm):
            msg = f'form: must be one of {", ".join(get_args(PIDForm))}, got {self.form!r}'
            raise ValueError(msg)
        extra = {} if limits is None else {'limits': limits}
        return PIDConfig(
            K_c=self.K_c,
            tau_i_s=self.tau_i_s,
            tau_d_s=self.tau_d_s,
            form=self.form,  # type: ignore[arg-type]  # checked above
            sample_time_s=sample_time_s,
            **extra,
        )


def supervised_default(config: Any, settings: BackupSettings) -> Any:
    """The controller node's parameter config: ``config`` extended by ``active`` when the
    backup is enabled, else ``config`` itself."""
    return supervised_config(config) if settings.enabled else config


def supervised_controller(cls: type, config: Any, settings: BackupSettings) -> Any:
    """The loop controller of one controller node: ``cls(config)``, or with the backup enabled
    a :class:`SupervisedController` of ``cls(config)`` and the backup PI.

    ``config`` may carry ``active`` (a :func:`supervised_default` config); the supervised
    controller then starts with that controller active.

    Raises
    ------
    ValueError
        If the backup PI's settings are invalid for this controller (the message names the
        ``backup.*`` parameter).
    """
    if not settings.enabled:
        return cls(config)
    active: Active = 'backup' if getattr(config, 'active', 'adaptive') == 'backup' else 'adaptive'
    base = adaptive_config(config)
    try:
        pid = settings.pid_config(base.sample_time_s, getattr(base, 'limits', None))
    except ValueError as exc:
        msg = f'backup.{exc}'
        raise ValueError(msg) from None
    return SupervisedController(
        cls(base),
        PIDController(pid),
        active=active,
        start_from=settings.start_from,  # type: ignore[arg-type]  # checked by BackupSettings
        mean_forgetting=settings.mean_forgetting,
    )


class ModelReport:
    """The supervisor's side of ``set_model`` inside the controller node.

    :class:`SupervisedController` calls :meth:`observe_model` on every ``set_model``, as it
    calls a linked :class:`gpc_ros.supervision.supervisor.Supervisor` in-process; the controller
    node
    publishes the last call with every sample (:func:`report_parts`).
    """

    def __init__(self) -> None:
        self.A: Poly | None = None
        self.B: Poly | None = None
        self.design_stable = True

    def observe_model(self, A: Poly, B: Poly, *, design_stable: bool = True) -> None:
        self.A = np.asarray(A, dtype=float).copy()
        self.B = np.asarray(B, dtype=float).copy()
        self.design_stable = bool(design_stable)


def report_parts(report: ModelReport, active: str) -> list[tuple[str, list[float]]]:
    """The ``controller/supervised`` message parts (:data:`SUPERVISED_LABELS`)."""
    a = [] if report.A is None else [float(v) for v in report.A[1:]]
    b = [] if report.B is None else [float(v) for v in report.B]
    return [
        ('a', a),
        ('b', b),
        ('design_stable', [1.0 if report.design_stable else 0.0]),
        ('backup', [1.0 if active == 'backup' else 0.0]),
    ]


def apply_report(supervisor: Any, parts: Mapping[str, Sequence[float]]) -> bool:
    """Hand a ``controller/supervised`` message to ``supervisor.observe_model``.

    Calling it every sample with the last reported model is what the in-process supervised
    controller does on each ``set_model`` (``observe_model`` only stores the model and the
    flag). Returns False (nothing done) before the controller has had a model, or for a
    message without the expected parts.
    """
    b = list(parts.get('b', ()))
    stable = list(parts.get('design_stable', ()))
    if not b or len(stable) != 1 or not math.isfinite(stable[0]):
        return False
    A = np.array([1.0, *parts.get('a', ())], dtype=float)
    supervisor.observe_model(A, np.array(b, dtype=float), design_stable=stable[0] >= 0.5)
    return True
