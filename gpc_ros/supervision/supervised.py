"""The supervised controller: the adaptive controller plus the backup PI behind one contract
(:class:`SupervisedController`), with the generated config types that extend a controller
config by the field ``active`` (``supervised_config``, ``adaptive_config``).
"""

from __future__ import annotations

import math
from dataclasses import field, fields, is_dataclass, make_dataclass
from typing import Any, Literal, Protocol, get_args

import numpy as np

from gpc_ros.core.poly import Poly, max_abs_root
from gpc_ros.supervision.config import Active

__all__ = ['ModelObserver', 'SupervisedController', 'adaptive_config', 'supervised_config']

# ------------------------------------------------------------------------------------------
# The supervised controller: adaptive controller plus backup PI behind one contract


_SUPERVISED_TYPES: dict[type, type] = {}
_BASE_TYPES: dict[type, type] = {}


def _supervised_type(base: type) -> type:
    """``base`` extended by the field ``active`` ('adaptive' or 'backup')."""
    if base in _BASE_TYPES:
        return base
    cached = _SUPERVISED_TYPES.get(base)
    if cached is not None:
        return cached
    base_post_init = getattr(base, '__post_init__', None)

    def post_init(self: Any) -> None:
        if base_post_init is not None:
            base_post_init(self)
        if self.active not in get_args(Active):
            msg = f"active: must be 'adaptive' or 'backup', got {self.active!r}"
            raise ValueError(msg)

    doc = "controller in use: 'adaptive' or 'backup' (the backup PI; switched bumplessly)"
    cls = make_dataclass(
        f'Supervised{base.__name__}',
        [('active', 'str', field(default='adaptive', metadata={'doc': doc}))],
        bases=(base,),
        frozen=True,
        namespace={'__post_init__': post_init},
    )
    _SUPERVISED_TYPES[base] = cls
    _BASE_TYPES[cls] = base
    return cls


def supervised_config(config: Any, active: Active | None = None) -> Any:
    """``config`` extended by the field ``active`` (the config of a
    :class:`SupervisedController`); an extended config keeps its ``active`` unless given."""
    cls = _supervised_type(type(config))
    values = {f.name: getattr(config, f.name) for f in fields(config) if f.init}
    if active is not None or 'active' not in values:
        values['active'] = active or 'adaptive'
    return cls(**values)


def adaptive_config(config: Any) -> Any:
    """The adaptive controller's own config of a :func:`supervised_config` (``active``
    dropped); any other config unchanged."""
    base = _BASE_TYPES.get(type(config))
    if base is None:
        return config
    return base(**{f.name: getattr(config, f.name) for f in fields(base) if f.init})


class ModelObserver(Protocol):
    """What :class:`SupervisedController` tells on each ``set_model`` (a :class:`Supervisor`,
    or the controller node's report of it, :class:`gpc_ros.supervision.backup.ModelReport`)."""

    def observe_model(self, A: Poly, B: Poly, *, design_stable: bool = True) -> None: ...


def _closed_loop_stable(law: Any, A: Poly, B: Poly) -> bool:
    """Nominal stability: roots of ``T A Δ + q^-1 B S`` inside the unit circle (2.3.4)."""
    if law is None:
        return False
    left = np.convolve(np.convolve(np.asarray(law.T, float), A), [1.0, -1.0])
    right = np.concatenate([[0.0], np.convolve(B, np.asarray(law.S, float))])
    n = max(left.size, right.size)
    char = np.zeros(n)
    char[: left.size] += left
    char[: right.size] += right
    try:
        return max_abs_root(char) < 1.0
    except (np.linalg.LinAlgError, ValueError):
        return False


class SupervisedController:
    """An adaptive controller and a backup PI behind the one controller contract.

    Both controllers are stepped every sample with the *applied* value of the last sample
    (``u_applied``), so the inactive one tracks the actuator through the velocity-form
    anti-windup of :class:`gpc_ros.control.control_law.IncrementalController`: its output and its
    Δu history equal what was applied, and a switch in either direction is bumpless (the
    first move of the new controller is its own increment from the current u).

    ``config`` is the adaptive controller's config extended by ``active``; ``retune`` with
    such a config (``apply_changes(ctrl.config, {'n2': 12, 'active': 'backup'})``) retunes the
    adaptive controller and selects the active one. ``set_model`` redesigns the adaptive
    controller, and tells a linked :class:`Supervisor` the model and whether its nominal
    closed loop is stable.

    ``start_from='mean'`` restarts the newly active controller at the exponentially filtered
    output (forgetting factor ``mean_forgetting``) instead of the current one: a deliberate
    step to the mean level, for switching out of a large oscillation whose current output may
    be at an extreme. The default ``'current'`` is the exactly bumpless transfer.
    """

    def __init__(
        self,
        adaptive: Any,
        backup: Any,
        *,
        supervisor: ModelObserver | None = None,
        active: Active = 'adaptive',
        start_from: Literal['current', 'mean'] = 'current',
        mean_forgetting: float = 0.9,
    ) -> None:
        if not is_dataclass(adaptive.config):
            msg = 'adaptive: its config must be a dataclass'
            raise TypeError(msg)
        self.adaptive = adaptive
        self.backup = backup
        self.supervisor = supervisor
        self._base_type: type[Any] = type(adaptive.config)
        if active not in get_args(Active):
            msg = f"active: must be 'adaptive' or 'backup', got {active!r}"
            raise ValueError(msg)
        if start_from not in ('current', 'mean'):
            msg = f"start_from: must be 'current' or 'mean', got {start_from!r}"
            raise ValueError(msg)
        if not 0.0 <= mean_forgetting < 1.0:
            msg = f'mean_forgetting: must be in [0, 1), got {mean_forgetting!r}'
            raise ValueError(msg)
        self.start_from = start_from
        self.mean_forgetting = mean_forgetting
        self._active: Active = active
        self._u_last: float | None = None
        self._u_mean: float | None = None
        self._y_last = 0.0
        self._restart: Any = None
        self.switches: list[tuple[int, Active]] = []
        self._t = 0

    @property
    def active(self) -> Active:
        return self._active

    @property
    def config(self) -> Any:
        return supervised_config(self.adaptive.config, self._active)

    @property
    def diagnostics(self) -> Any:
        """The active controller's diagnostics."""
        return (self.backup if self._active == 'backup' else self.adaptive).diagnostics

    @property
    def constraints_active(self) -> int | None:
        """The constrained GPC's active-limit count while it is the active controller."""
        if self._active == 'backup':
            return None
        count: int | None = getattr(self.adaptive, 'constraints_active', None)
        return count

    @property
    def qp_fallback(self) -> bool | None:
        """Whether the constrained GPC's last QP failed, while it is the active controller."""
        if self._active == 'backup':
            return None
        failed: bool | None = getattr(self.adaptive, 'qp_fallback', None)
        return failed

    @property
    def runtime(self) -> Any:
        return (self.backup if self._active == 'backup' else self.adaptive).runtime

    def retune(self, config: Any) -> None:
        values = {f.name: getattr(config, f.name) for f in fields(self._base_type) if f.init}
        self.adaptive.retune(self._base_type(**values))
        active = getattr(config, 'active', self._active)
        if active != self._active:
            self._active = active
            self.switches.append((self._t, active))
            if self.start_from == 'mean' and self._u_mean is not None:
                # restart the new controller at the recent mean output, not at an extreme of
                # an oscillation; its first step then does not track the last output
                self._restart = self.backup if active == 'backup' else self.adaptive
                self._restart.reset(self._u_mean, self._y_last)

    def reset(self, u: float | None = None, y: float = 0.0) -> None:
        self.adaptive.reset(u, y)
        self.backup.reset(u, y)
        self._u_last = None

    def set_model(self, A: Poly, B: Poly) -> bool:
        ok = bool(self.adaptive.set_model(A, B))
        if self.supervisor is not None:
            law = getattr(self.adaptive.runtime, 'law', None)
            a, b = np.asarray(A, float), np.asarray(B, float)
            self.supervisor.observe_model(a, b, design_stable=_closed_loop_stable(law, a, b))
        return ok

    def set_mode(self, mode: Any, manual_output: float | None = None) -> None:
        self.adaptive.set_mode(mode, manual_output)
        self.backup.set_mode(mode, manual_output)

    def step(self, w: float, y: float, *, u_applied: float | None = None) -> float:
        applied = u_applied if u_applied is not None else self._u_last
        restart, self._restart = self._restart, None
        a_applied = None if restart is self.adaptive else applied
        b_applied = None if restart is self.backup else applied
        u_a = float(self.adaptive.step(w, y, u_applied=a_applied))
        u_b = float(self.backup.step(w, y, u_applied=b_applied))
        u = u_b if self._active == 'backup' else u_a
        self._u_last = u
        if math.isfinite(y):
            self._y_last = y
        lam = self.mean_forgetting
        if math.isfinite(u):
            self._u_mean = u if self._u_mean is None else lam * self._u_mean + (1 - lam) * u
        self._t += 1
        return u
