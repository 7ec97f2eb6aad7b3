"""Discrete linear plants of thesis chapter 5: Table 5.1 processes A-F and Table 5.4.

The plant is the regulatory model (5.1.1)

    A y(t) = B u(t-1) + d_u(t) + A d_y(t)

with ``d_u`` an input step disturbance (through ``1/A``) and ``d_y`` an output step disturbance,
plus additive white Gaussian measurement noise. Polynomials follow :mod:`gpc_ros.core.poly`
(ascending powers of q^-1, dead time = leading zeros of ``B``). The noise-free part obeys
``A y_p(t) = B u(t-1) + d_u(t)`` and the measurement is ``y = y_p + d_y + noise``, which is
(5.1.1) exactly.

A plant may switch its coefficients at given samples (time-varying Process C, Table 5.4). The
signal history (past inputs and outputs) is kept across a switch; only the difference equation
changes.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from gpc_ros.core.contracts import PlantSample
from gpc_ros.core.poly import Poly, as_poly, at_one, zoh_discretize
from plant_sim._validate import finite, integer, limit, non_negative, positive

__all__ = [
    'TABLE_5_1',
    'TABLE_5_4',
    'ContinuousProcess',
    'LinearPlant',
    'LinearPlantConfig',
    'LinearPlantState',
    'ModelSegment',
    'Prbs',
    'PrbsConfig',
    'make_linear_process',
    'table_5_1_model',
    'time_varying_c_segments',
]


# ------------------------------------------------------------------------------------------
# Configuration


@dataclass(frozen=True, slots=True)
class ModelSegment:
    """The true model ``A y(t) = B u(t-1)`` in force from sample ``start_sample`` on.

    Parameters
    ----------
    start_sample
        First sample index ``t`` whose step ``y(t) -> y(t+1)`` uses this model.
    A, B
        Monic ``A`` and ``B`` (dead time as leading zeros), ascending powers of q^-1.
    label
        A short description (Table 5.4 "Description" column).
    """

    start_sample: int
    A: Poly
    B: Poly
    label: str = ''

    def __post_init__(self) -> None:
        integer('start_sample', self.start_sample, minimum=0)
        A = as_poly(self.A, name='A')
        B = as_poly(self.B, name='B')
        if A[0] != 1.0:
            msg = f'A: must be monic (A[0] = 1), got A[0] = {A[0]!r}'
            raise ValueError(msg)
        object.__setattr__(self, 'A', A)
        object.__setattr__(self, 'B', B)


@dataclass(frozen=True, slots=True)
class LinearPlantConfig:
    """Settings of :class:`LinearPlant`.

    Parameters
    ----------
    segments
        The model schedule, sorted by ``start_sample``; the first segment starts at sample 0.
        A fixed plant has one segment (see :meth:`fixed`).
    sample_time_s
        Sample time T_s (1 s for processes A-E, 0.1 s for F, thesis L2247).
    noise_std
        Standard deviation of the additive Gaussian measurement noise (0 = none).
    seed
        Seed of the numpy ``Generator`` of the noise; ``reset()`` restarts the sequence.
    u_min, u_max
        Actuator limits; ``u`` is clamped and the clamped value reported as ``u_applied``
        (thesis 1.10 anti-windup note: the applied value is what the controller must use).
    u_initial
        Input of the initial steady state: before sample 0 the plant has been at rest with
        ``u = u_initial`` and the initial disturbances, ``y_p = (B(1) u_initial + d_u)/A(1)``.
    input_disturbance, output_disturbance
        Initial ``d_u`` and ``d_y`` of (5.1.1); both can be changed while running.
    """

    segments: tuple[ModelSegment, ...]
    sample_time_s: float = 1.0
    noise_std: float = 0.0
    seed: int = 0
    u_min: float = -math.inf
    u_max: float = math.inf
    u_initial: float = 0.0
    input_disturbance: float = 0.0
    output_disturbance: float = 0.0

    def __post_init__(self) -> None:
        segments = tuple(self.segments)
        if not segments:
            msg = 'segments: at least one model segment is needed, got ()'
            raise ValueError(msg)
        for segment in segments:
            if not isinstance(segment, ModelSegment):
                msg = f'segments: items must be ModelSegment, got {segment!r}'
                raise ValueError(msg)
        starts = [s.start_sample for s in segments]
        if starts[0] != 0 or any(b <= a for a, b in itertools.pairwise(starts)):
            msg = f'segments: start samples must begin at 0 and increase, got {starts!r}'
            raise ValueError(msg)
        object.__setattr__(self, 'segments', segments)
        positive('sample_time_s', self.sample_time_s)
        non_negative('noise_std', self.noise_std)
        integer('seed', self.seed, minimum=0)
        u_min = limit('u_min', self.u_min)
        u_max = limit('u_max', self.u_max)
        if not u_min < u_max:
            msg = f'u_min, u_max: need u_min < u_max, got {u_min!r}, {u_max!r}'
            raise ValueError(msg)
        u_initial = finite('u_initial', self.u_initial)
        if not u_min <= u_initial <= u_max:
            msg = f'u_initial: must lie within [u_min, u_max], got {u_initial!r}'
            raise ValueError(msg)
        finite('input_disturbance', self.input_disturbance)
        finite('output_disturbance', self.output_disturbance)

    @classmethod
    def fixed(cls, A: npt.ArrayLike, B: npt.ArrayLike, **settings: object) -> LinearPlantConfig:
        """A time-invariant plant ``A y(t) = B u(t-1)`` with the other settings as keywords."""
        segment = ModelSegment(0, as_poly(A, name='A'), as_poly(B, name='B'))
        return cls((segment,), **settings)  # type: ignore[arg-type]


@dataclass(frozen=True, slots=True)
class LinearPlantState:
    """Read-only snapshot of a :class:`LinearPlant`.

    ``y_history[i]`` is the noise-free ``y_p(t-i)`` and ``u_history[i]`` is ``u_applied(t-1-i)``.
    """

    sample: int
    y_true: float
    y_history: tuple[float, ...]
    u_history: tuple[float, ...]
    input_disturbance: float
    output_disturbance: float
    segment_label: str


# ------------------------------------------------------------------------------------------
# The plant


class LinearPlant:
    """A sampled linear plant following :class:`gpc_ros.core.contracts.Plant`.

    ``step(u)`` holds ``u(t)`` for one sample and returns ``y(t+1)``; that step uses the model
    of the segment that contains sample ``t`` (so a controller given :meth:`true_model` at ``t``
    designs ``u(t)`` with the exact parameters, thesis 5.2.4).

    Signals reported: ``y_true`` (noise-free output incl. ``d_y``), ``noise``, ``d_u``, ``d_y``,
    ``u_requested`` and ``segment`` (index of the model segment used for the step).
    """

    def __init__(self, config: LinearPlantConfig) -> None:
        if not isinstance(config, LinearPlantConfig):
            msg = f'config: must be a LinearPlantConfig, got {config!r}'
            raise ValueError(msg)
        self._config = config
        self._starts = [s.start_sample for s in config.segments]
        # Coefficient lists (python floats: a step must stay cheap).
        self._a = [[float(c) for c in s.A[1:]] for s in config.segments]
        self._b = [[float(c) for c in s.B] for s in config.segments]
        self._ny = max(1, *(len(a) for a in self._a))
        self._nu = max(1, *(len(b) for b in self._b))
        self._t = 0
        self._seg = 0
        self._yh: list[float] = []
        self._uh: list[float] = []
        self._d_u = 0.0
        self._d_y = 0.0
        self._rng = np.random.default_rng(config.seed)
        self.reset()

    # -- contract -----------------------------------------------------------------------------

    @property
    def sample_time_s(self) -> float:
        """Sample time T_s in seconds."""
        return self._config.sample_time_s

    @property
    def config(self) -> LinearPlantConfig:
        """The settings (frozen; build a new plant with ``dataclasses.replace`` to retune)."""
        return self._config

    def reset(self) -> PlantSample:
        """Return to the initial steady state and the start of the noise sequence; report y(0)."""
        cfg = self._config
        self._rng = np.random.default_rng(cfg.seed)
        self._t = 0
        self._seg = 0
        self._d_u = float(cfg.input_disturbance)
        self._d_y = float(cfg.output_disturbance)
        segment = cfg.segments[0]
        a_one = at_one(segment.A)
        u0 = float(cfg.u_initial)
        # Steady state of A y_p = B u(t-1) + d_u: y_p = (B(1) u + d_u)/A(1).
        y0 = (at_one(segment.B) * u0 + self._d_u) / a_one if a_one != 0.0 else 0.0
        self._yh = [y0] * self._ny
        self._uh = [u0] * self._nu
        return self._sample(u0, u0)

    def step(self, u: float) -> PlantSample:
        """Hold ``u`` for one sample and report ``y(t+1)``.

        Raises
        ------
        ValueError
            If ``u`` is not a finite number (never silently propagated).
        """
        u_requested = finite('u', u)
        cfg = self._config
        u_applied = min(max(u_requested, cfg.u_min), cfg.u_max)
        while self._seg + 1 < len(self._starts) and self._t >= self._starts[self._seg + 1]:
            self._seg += 1
        a = self._a[self._seg]
        b = self._b[self._seg]
        uh = self._uh
        yh = self._yh
        uh.insert(0, u_applied)  # uh[j] = u(t-j)
        uh.pop()
        # y_p(t+1) = -a1 y_p(t) - a2 y_p(t-1) ... + b0 u(t) + b1 u(t-1) ... + d_u   (5.1.1)
        y_next = self._d_u
        for i, ai in enumerate(a):
            y_next -= ai * yh[i]
        for j, bj in enumerate(b):
            y_next += bj * uh[j]
        yh.insert(0, y_next)
        yh.pop()
        self._t += 1
        return self._sample(u_requested, u_applied)

    def _sample(self, u_requested: float, u_applied: float) -> PlantSample:
        y_true = self._yh[0] + self._d_y
        noise = (
            self._config.noise_std * float(self._rng.standard_normal())
            if self._config.noise_std > 0.0
            else 0.0
        )
        signals = {
            'y_true': y_true,
            'noise': noise,
            'd_u': self._d_u,
            'd_y': self._d_y,
            'u_requested': u_requested,
            'segment': float(self._seg),
        }
        return PlantSample(y=y_true + noise, u_applied=u_applied, signals=signals)

    # -- disturbances (settable while running) -------------------------------------------------

    @property
    def input_disturbance(self) -> float:
        """``d_u`` of (5.1.1), applied from the next step on."""
        return self._d_u

    @input_disturbance.setter
    def input_disturbance(self, value: float) -> None:
        self._d_u = finite('input_disturbance', value)

    @property
    def output_disturbance(self) -> float:
        """``d_y`` of (5.1.1); it shows in the next reported sample."""
        return self._d_y

    @output_disturbance.setter
    def output_disturbance(self, value: float) -> None:
        self._d_y = finite('output_disturbance', value)

    # -- true model and state ------------------------------------------------------------------

    def true_model(self, sample: int | None = None) -> tuple[Poly, Poly]:
        """The exact ``(A, B)`` used for the step from ``sample`` (default: the current one).

        Thesis 5.2.4: "the controller receives the exact parameters", delay included.
        """
        t = self._t if sample is None else integer('sample', sample, minimum=0)
        segment = self._config.segments[0]
        for candidate in self._config.segments:
            if candidate.start_sample <= t:
                segment = candidate
        return segment.A.copy(), segment.B.copy()

    @property
    def sample(self) -> int:
        """Index ``t`` of the last reported sample ``y(t)``."""
        return self._t

    @property
    def state(self) -> LinearPlantState:
        """A read-only snapshot of the internal state."""
        seg_index = self._seg
        while seg_index + 1 < len(self._starts) and self._t >= self._starts[seg_index + 1]:
            seg_index += 1
        return LinearPlantState(
            sample=self._t,
            y_true=self._yh[0] + self._d_y,
            y_history=tuple(self._yh),
            u_history=tuple(self._uh),
            input_disturbance=self._d_u,
            output_disturbance=self._d_y,
            segment_label=self._config.segments[seg_index].label,
        )


# ------------------------------------------------------------------------------------------
# Table 5.1 and Table 5.4


@dataclass(frozen=True, slots=True)
class ContinuousProcess:
    """A continuous transfer function ``num(s)/den(s)`` (descending powers of s) and its T_s."""

    num_s: tuple[float, ...]
    den_s: tuple[float, ...]
    sample_time_s: float
    description: str = ''
    dead_time_s: float = 0.0

    def discretize(self) -> tuple[Poly, Poly]:
        """Exact ZOH model ``(A, B)`` via :func:`gpc_ros.core.poly.zoh_discretize`."""
        return zoh_discretize(
            self.num_s, self.den_s, self.sample_time_s, dead_time_s=self.dead_time_s
        )


def _den(*taus: float) -> tuple[float, ...]:
    """``prod (1 + tau s)`` in descending powers of s."""
    den = np.array([1.0])
    for tau in taus:
        den = np.convolve(den, [tau, 1.0])
    return tuple(float(c) for c in den)


TABLE_5_1: Final[dict[str, ContinuousProcess]] = {
    'A': ContinuousProcess((1.0,), _den(10.0), 1.0, 'first order'),
    'B': ContinuousProcess((1.0,), _den(3.0, 5.0), 1.0, 'second-order benchmark'),
    'C': ContinuousProcess((1.0,), _den(1.0, 3.0, 5.0), 1.0, 'third order, discrete NMP zero'),
    'D': ContinuousProcess((-1.0,), _den(5.0, -3.0), 1.0, 'open-loop unstable and NMP'),
    'E': ContinuousProcess((-2.0, 1.0), _den(6.0, 2.0), 1.0, 'continuous NMP (inverse response)'),
    'F': ContinuousProcess(
        (2.0 * 229.0,),
        tuple(float(c) for c in np.convolve([1.0, 1.0], [1.0, 30.0, 229.0])),
        0.1,
        "Rohrs' benchmark, unmodelled high-frequency dynamics",
    ),
}
"""Thesis Table 5.1 [L2237-2250]: the continuous processes and their sample times."""

TABLE_5_4: Final[tuple[tuple[int, float, float, float, float, float, str], ...]] = (
    # start sample, K_p, t_d, tau_p1, tau_p2, tau_p3, description
    (0, 1.0, 0.0, 1.0, 3.0, 5.0, 'nominal'),
    (150, 1.0, 3.0, 1.0, 3.0, 5.0, 'time delay added'),
    (250, 100.0, 0.0, 1.0, 3.0, 5.0, 'gain change'),
    (350, 1.0, 0.0, 1.0, 30.0, 5.0, 'dynamics change'),
    (450, 1.0, 0.0, 1.0, -3.0, 5.0, 'unstable process'),
)
"""Thesis Table 5.4 [L2365-2377]: ``K_p e^{-t_d s}/((1+s tau1)(1+s tau2)(1+s tau3))``, T_s = 1."""


def table_5_1_model(name: str) -> tuple[Poly, Poly]:
    """Exact ZOH ``(A, B)`` of a Table 5.1 process ``'A'`` .. ``'F'``.

    Raises
    ------
    ValueError
        For an unknown name (the message lists the valid ones).
    """
    if name not in TABLE_5_1:
        msg = f'name: unknown Table 5.1 process {name!r}; valid: {sorted(TABLE_5_1)}'
        raise ValueError(msg)
    return TABLE_5_1[name].discretize()


def time_varying_c_segments() -> tuple[ModelSegment, ...]:
    """The five model segments of the time-varying Process C (Table 5.4), T_s = 1."""
    segments = []
    for start, gain, dead_time, tau1, tau2, tau3, label in TABLE_5_4:
        A, B = zoh_discretize((gain,), _den(tau1, tau2, tau3), 1.0, dead_time_s=dead_time)
        segments.append(ModelSegment(start, A, B, label))
    return tuple(segments)


def make_linear_process(name: str, **settings: object) -> LinearPlant:
    """A Table 5.1 process (``'A'`` .. ``'F'``) or ``'C_time_varying'`` (Table 5.4).

    ``settings`` are the :class:`LinearPlantConfig` fields other than ``segments`` and
    ``sample_time_s`` (which the thesis fixes): ``noise_std``, ``seed``, ``u_min``, ``u_max``,
    ``u_initial``, ``input_disturbance``, ``output_disturbance``.
    """
    for fixed_field in ('segments', 'sample_time_s'):
        if fixed_field in settings:
            msg = f'{fixed_field}: is fixed by the thesis for process {name!r}, got a value'
            raise ValueError(msg)
    if name == 'C_time_varying':
        segments = time_varying_c_segments()
        sample_time_s = 1.0
    else:
        A, B = table_5_1_model(name)
        segments = (ModelSegment(0, A, B, TABLE_5_1[name].description),)
        sample_time_s = TABLE_5_1[name].sample_time_s
    try:
        config = LinearPlantConfig(segments, sample_time_s=sample_time_s, **settings)  # type: ignore[arg-type]
    except TypeError as exc:
        msg = f'settings: {exc}'
        raise ValueError(msg) from None
    return LinearPlant(config)


# ------------------------------------------------------------------------------------------
# PRBS


@dataclass(frozen=True, slots=True)
class PrbsConfig:
    """Settings of :class:`Prbs`.

    Parameters
    ----------
    amplitude
        Output is ``offset + amplitude`` for a 1 bit and ``offset - amplitude`` for a 0 bit.
    clock_period_samples
        Each bit is held for this many samples.
    seed
        Initial 9-bit register state, 1 .. 511 (the all-zero state is the one excluded state).
    offset
        Mean level around which the sequence switches.
    """

    amplitude: float = 1.0
    clock_period_samples: int = 1
    seed: int = 1
    offset: float = 0.0

    def __post_init__(self) -> None:
        finite('amplitude', self.amplitude)
        integer('clock_period_samples', self.clock_period_samples, minimum=1)
        seed = integer('seed', self.seed, minimum=1)
        if seed > 511:
            msg = f'seed: must be a nonzero 9-bit state 1 .. 511, got {seed!r}'
            raise ValueError(msg)
        finite('offset', self.offset)


class Prbs:
    """Pseudo-random binary sequence from a 9-bit maximal-length LFSR, ``x^9 + x^5 + 1``.

    Period 511 bits (256 ones, 255 zeros), so ``511 * clock_period_samples`` samples.
    """

    PERIOD_BITS: Final[int] = 511

    def __init__(self, config: PrbsConfig | None = None) -> None:
        self._config = config if config is not None else PrbsConfig()
        self._state = self._config.seed
        self._count = 0
        self._bit = 0

    @property
    def config(self) -> PrbsConfig:
        """The settings."""
        return self._config

    @property
    def period_samples(self) -> int:
        """Period of the output in samples."""
        return self.PERIOD_BITS * self._config.clock_period_samples

    def reset(self) -> None:
        """Restart from the seed state."""
        self._state = self._config.seed
        self._count = 0

    def _clock(self) -> int:
        state = self._state
        bit = ((state >> 8) ^ (state >> 4)) & 1  # feedback taps x^9 and x^5
        self._state = ((state << 1) | bit) & 0x1FF
        return bit

    def next(self) -> float:
        """The next sample of the sequence."""
        if self._count == 0:
            self._bit = self._clock()
        self._count = (self._count + 1) % self._config.clock_period_samples
        sign = 1.0 if self._bit else -1.0
        return self._config.offset + sign * self._config.amplitude

    def generate(self, n: int) -> npt.NDArray[np.float64]:
        """The next ``n`` samples as an array."""
        count = integer('n', n, minimum=0)
        return np.array([self.next() for _ in range(count)], dtype=float)
