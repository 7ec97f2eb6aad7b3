"""Noise floors of the instability monitor, measured on the loop it watches (issue 15 item 2).

The trend analyser of the operations supervisor (10.1.2.1, Gertler and Chang 1986) calls a
growth of the block means of ``|e|`` (or ``|Δu|``) an instability only above a floor: block
means below it are noise. A fixed floor suits one plant (0.1 suits Process C, σ = 0.05; the
stirred tank without deflector, σ = 0.6 °C, gives noise block means near 0.5). Here the floor
comes from what the monitor has measured in settled regulation, so that noise alone exceeds
it rarely:

The false-alarm test
    The growth test fires only when the last of its growing block means exceeds the floor.
    The floor is set so that a block mean of ``n`` samples of white Gaussian noise of the
    measured σ exceeds it with probability at most ``p_block = p_hour · n T_s/3600``; by the
    union bound over the blocks of an hour, noise gives an alarm with probability below
    ``p_hour`` (default 1e-4) per hour of operation. Two bounds, the larger is used:

    - white noise: the Chernoff bound ``P(mean of n |Z|σ >= aσ) <= exp(-n I(a))``,
      ``I(a) = sup_s [s a - ln M(s)]``, ``M(s) = E e^{s|Z|} = 2 e^{s²/2} Φ(s)``, with σ the
      upper confidence bound ``σ̂ sqrt(m/χ²_m(p_block))`` of the RMS over the ``m`` settled
      samples (so a short learning period gives a higher floor, not a lower one);
    - coloured noise: ``μ_b + z s_b`` with μ_b, s_b the mean and spread of the measured
      settled block means and ``z = Φ^{-1}(1 - p_block)`` (once ``min_blocks`` are measured):
      a closed loop filters its noise, and its block means scatter more than white noise's.

ROS-free; scipy (special functions) is loaded at first use.
"""

from __future__ import annotations

import math
from statistics import NormalDist

from gpc_ros.core.lazy import lazy_module

_stats = lazy_module('scipy.stats', globals(), '_stats')

__all__ = ['NoiseLevel', 'block_probability', 'white_noise_floor']

_SQRT2 = math.sqrt(2.0)


def _log_mgf_abs_normal(s: float) -> float:
    """``ln E e^{s|Z|} = ln 2 + s²/2 + ln Φ(s)`` for standard normal Z."""
    return math.log(2.0) + 0.5 * s * s + math.log(0.5 * math.erfc(-s / _SQRT2))


def _mean_abs_normal_given(s: float) -> float:
    """``d/ds ln M(s) = s + φ(s)/Φ(s)`` (increasing from E|Z| = 0.798 at s = 0)."""
    phi = math.exp(-0.5 * s * s) / math.sqrt(2.0 * math.pi)
    return s + phi / (0.5 * math.erfc(-s / _SQRT2))


def _rate(a: float) -> float:
    """Cramér rate ``I(a) = sup_{s>=0} [s a - ln M(s)]`` of the mean of ``|Z|``."""
    if a <= math.sqrt(2.0 / math.pi):
        return 0.0
    lo, hi = 0.0, max(1.0, 2.0 * a)
    for _ in range(80):  # s + φ/Φ = a, bisection (the function is increasing)
        mid = 0.5 * (lo + hi)
        if _mean_abs_normal_given(mid) < a:
            lo = mid
        else:
            hi = mid
    s = 0.5 * (lo + hi)
    return s * a - _log_mgf_abs_normal(s)


def white_noise_floor(sigma: float, n: int, p: float) -> float:
    """The level a mean of ``n`` samples of ``|N(0, σ²)|`` exceeds with probability <= ``p``.

    The Chernoff bound: the smallest ``aσ`` with ``exp(-n I(a)) <= p`` (module notes).
    """
    if not (sigma >= 0.0 and math.isfinite(sigma)) or n < 1 or not 0.0 < p < 1.0:
        msg = f'white_noise_floor: needs σ >= 0, n >= 1, 0 < p < 1, got {sigma!r}, {n!r}, {p!r}'
        raise ValueError(msg)
    target = math.log(1.0 / p) / n
    lo, hi = math.sqrt(2.0 / math.pi), 2.0
    while _rate(hi) < target:
        hi *= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _rate(mid) < target:
            lo = mid
        else:
            hi = mid
    return hi * sigma


def block_probability(p_hour: float, block_samples: int, sample_time_s: float) -> float:
    """``p_block = p_hour · n T_s/3600``: one block's share of the hourly false-alarm rate."""
    return min(0.5, p_hour * block_samples * sample_time_s / 3600.0)


class NoiseLevel:
    """Running measurement of one signal (``|e|`` or ``|Δu|``) in settled regulation.

    Exponentially weighted over about ``memory`` samples (and ``memory/n`` blocks), so the
    floor follows a change of the noise. ``floor`` is None until a block has been measured.
    """

    def __init__(self, memory: int = 2000, min_blocks: int = 5) -> None:
        self.memory = memory
        self.min_blocks = min_blocks
        self.reset()

    def reset(self) -> None:
        self._sq = 0.0  # EW mean of x²
        self._m = 0.0  # samples measured (capped at memory)
        self._bm = 0.0  # EW mean of block means
        self._bsq = 0.0  # EW mean of squared block means
        self._nb = 0.0

    def add_block(self, values: list[float]) -> None:
        """Take the samples of one settled block."""
        n = len(values)
        if n == 0:
            return
        mean_abs = sum(abs(v) for v in values) / n
        mean_sq = sum(v * v for v in values) / n
        self._m = min(self._m + n, float(self.memory))
        w = n / self._m
        self._sq += w * (mean_sq - self._sq)
        self._nb = min(self._nb + 1, max(1.0, self.memory / n))
        wb = 1.0 / self._nb
        self._bm += wb * (mean_abs - self._bm)
        self._bsq += wb * (mean_abs * mean_abs - self._bsq)

    @property
    def samples(self) -> int:
        return int(self._m)

    @property
    def sigma(self) -> float:
        """RMS over the settled samples (σ of zero-mean noise)."""
        return math.sqrt(max(self._sq, 0.0))

    def floor(self, n: int, p_block: float) -> float | None:
        """The larger of the two bounds of the module notes; None before any block."""
        if self._m < 1:
            return None
        m = max(int(self._m), 1)
        chi2 = float(_stats.chi2.ppf(p_block, m))
        sigma_up = self.sigma * math.sqrt(m / chi2) if chi2 > 0 else math.inf
        level = white_noise_floor(sigma_up, n, p_block)
        if self._nb >= self.min_blocks:
            spread = math.sqrt(max(self._bsq - self._bm * self._bm, 0.0))
            z = NormalDist().inv_cdf(1.0 - p_block)
            level = max(level, self._bm + z * spread)
        return level
