"""Polynomials in the backward shift operator q^-1: the one convention of the project.

A polynomial ``X(q^-1) = x0 + x1 q^-1 + ... + xn q^-n`` is a 1-D float array whose index ``i``
holds the coefficient of ``q^-i``; this is the coefficient layout of ``scipy.signal.lfilter``.
``A`` and ``C`` are monic. The process is ``A y(t) = B u(t-1) + ...`` (thesis 1.1.1): the unit
sample delay of the zero-order hold is implicit in the ``u(t-1)`` and physical dead time of ``d``
samples is ``d`` leading zeros of ``B``.

Multiplication is ``np.convolve``; addition pads at the tail. Only :func:`to_dlti` and
:func:`zoh_discretize` talk to scipy.signal's descending powers of z.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from scipy import signal

Poly = npt.NDArray[np.float64]

DELTA: Poly = np.array([1.0, -1.0])
"""The differencing operator ``Δ = 1 - q^-1``."""

_STABILITY_MARGIN = 1e-9


def as_poly(coefficients: Iterable[float] | npt.ArrayLike, *, name: str = 'polynomial') -> Poly:
    """Return the coefficients as a finite, non-empty 1-D float array.

    Raises
    ------
    ValueError
        If the input is empty, not one-dimensional or holds a non-finite number; the message
        names ``name`` and the value.
    """
    try:
        array = np.atleast_1d(np.asarray(coefficients, dtype=float)).ravel()
    except (TypeError, ValueError) as exc:
        msg = f'{name}: cannot read {coefficients!r} as polynomial coefficients ({exc})'
        raise ValueError(msg) from None
    if array.size == 0:
        msg = f'{name}: a polynomial needs at least one coefficient, got {coefficients!r}'
        raise ValueError(msg)
    if not np.all(np.isfinite(array)):
        msg = f'{name}: coefficients must be finite, got {array.tolist()!r}'
        raise ValueError(msg)
    return array


def trim(p: Poly, *, atol: float = 0.0) -> Poly:
    """Drop trailing coefficients whose magnitude is at most ``atol`` (keeps at least one)."""
    n = p.size
    while n > 1 and abs(p[n - 1]) <= atol:
        n -= 1
    return p[:n].copy()


def degree(p: Poly) -> int:
    """Degree in q^-1, trailing zeros ignored."""
    return int(trim(p).size - 1)


def mul(*polys: Poly) -> Poly:
    """Product of polynomials (``np.convolve``); the empty product is ``1``."""
    result: Poly = np.array([1.0])
    for p in polys:
        result = np.convolve(result, p)
    return result


def add(a: Poly, b: Poly) -> Poly:
    """Sum of two polynomials, padding the shorter one at the tail."""
    n = max(a.size, b.size)
    out = np.zeros(n)
    out[: a.size] += a
    out[: b.size] += b
    return out


def sub(a: Poly, b: Poly) -> Poly:
    """Difference ``a - b``."""
    return add(a, -b)


def shift(p: Poly, samples: int) -> Poly:
    """Multiply by ``q^-samples`` (prepend zeros)."""
    if samples < 0:
        msg = f'shift: samples must be >= 0, got {samples}'
        raise ValueError(msg)
    return np.concatenate([np.zeros(samples), p])


def pad(p: Poly, length: int) -> Poly:
    """Zero-pad at the tail to ``length`` coefficients (never truncates)."""
    if p.size >= length:
        return p
    return np.concatenate([p, np.zeros(length - p.size)])


def at_one(p: Poly) -> float:
    """``X(1)``, the steady-state gain of the polynomial."""
    return float(np.sum(p))


def roots(p: Poly) -> npt.NDArray[np.complex128]:
    """Roots in the z-plane of ``X(z^-1)``.

    ``x0 + x1 z^-1 + ... + xn z^-n = z^-n (x0 z^n + ... + xn)``, so the ascending q^-1 array is
    the descending z array of the same polynomial; trailing zero coefficients are roots at
    infinity in z^-1 and are not returned.
    """
    q = trim(p)
    if q.size == 1:
        return np.zeros(0, dtype=complex)
    return np.asarray(np.roots(q), dtype=complex)


def from_roots(zs: Sequence[complex] | npt.ArrayLike, *, gain: float = 1.0) -> Poly:
    """Monic (times ``gain``) polynomial in q^-1 with the given z-plane roots."""
    coefficients = np.real_if_close(np.poly(np.asarray(zs, dtype=complex)), tol=1e6)
    return np.asarray(gain * np.real(coefficients), dtype=float)


def max_abs_root(p: Poly) -> float:
    """Spectral radius: the largest root magnitude (0 for a constant)."""
    r = roots(p)
    return float(np.max(np.abs(r))) if r.size else 0.0


def is_stable(p: Poly, *, margin: float = _STABILITY_MARGIN) -> bool:
    """True when every root lies strictly inside the unit circle."""
    return max_abs_root(p) < 1.0 - margin


def is_monic(p: Poly, *, atol: float = 1e-12) -> bool:
    """True when the q^0 coefficient is 1."""
    return bool(abs(p[0] - 1.0) <= atol)


def require_monic_stable(p: Poly, *, name: str) -> Poly:
    """Validate a design polynomial such as ``C_c``, ``C_e`` or ``P``.

    Raises
    ------
    ValueError
        If ``p`` is not monic or has a root on or outside the unit circle.
    """
    if not is_monic(p):
        msg = f'{name}: must be monic (leading coefficient 1), got {format_poly(p)}'
        raise ValueError(msg)
    if not is_stable(p):
        msg = (
            f'{name}: roots must lie inside the unit circle, got {format_poly(p)} '
            f'with max |root| = {max_abs_root(p):.4g}'
        )
        raise ValueError(msg)
    return p


def power(p: Poly, n: int) -> Poly:
    """``p ** n`` for ``n >= 0``."""
    return mul(*([p] * n))


def lfilter_ic(b: Poly, a: Poly, x: npt.ArrayLike) -> Poly:
    """``b(q^-1)/a(q^-1)`` applied to ``x`` from rest (a thin typed wrapper on lfilter)."""

    from scipy import signal  # noqa: PLC0415 - lazy: 0.6 s at import, nodes start faster

    return np.asarray(signal.lfilter(b, a, np.asarray(x, dtype=float)), dtype=float)


# ------------------------------------------------------------------------------------------
MAX_PARSED_DEGREE = 1000
"""The highest degree :func:`parse_poly` builds: a bigger power or delay is an error, not
minutes of arithmetic."""


# The scipy boundary: the only two functions that use descending powers of z.


def to_dlti(numerator: Poly, denominator: Poly, *, dt: float) -> signal.dlti:
    """``numerator(q^-1)/denominator(q^-1)`` as a ``scipy.signal.dlti`` (descending z).

    The delay is whatever the numerator's leading zeros say: to get the process
    ``q^-1 B/A`` pass ``shift(B, 1)``.
    """

    from scipy import signal  # noqa: PLC0415 - lazy: 0.6 s at import, nodes start faster

    n = max(numerator.size, denominator.size)
    return signal.dlti(pad(numerator, n), pad(denominator, n), dt=dt)


def zoh_discretize(
    num_s: Sequence[float],
    den_s: Sequence[float],
    sample_time_s: float,
    *,
    dead_time_s: float = 0.0,
    atol: float = 1e-12,
) -> tuple[Poly, Poly]:
    """Exact zero-order-hold discretisation of ``num_s(s)/den_s(s) e^{-dead_time s}``.

    Parameters
    ----------
    num_s, den_s
        Continuous-time numerator and denominator in descending powers of s (scipy layout).
    sample_time_s
        Sample time T_s.
    dead_time_s
        Dead time, a whole number ``d`` of samples; it becomes ``d`` leading zeros of ``B``.

    Returns
    -------
    A, B
        ``A`` monic, ``B`` such that the process is ``A y(t) = B u(t-1)``: the ZOH sample delay
        is implicit and dead time appears as leading zeros of ``B``.
    """
    if not (math.isfinite(sample_time_s) and sample_time_s > 0):
        msg = f'sample_time_s: must be a positive finite number, got {sample_time_s!r}'
        raise ValueError(msg)
    if not (math.isfinite(dead_time_s) and dead_time_s >= 0):
        msg = f'dead_time_s: must be a non-negative finite number, got {dead_time_s!r}'
        raise ValueError(msg)
    ratio = dead_time_s / sample_time_s
    d_whole = round(ratio)
    if abs(ratio - d_whole) > 1e-9:
        msg = (
            f'dead_time_s: must be a whole number of samples of {sample_time_s} s for a '
            f'discrete model, got {dead_time_s!r}'
        )
        raise ValueError(msg)
    num_d, den_d = _zoh_raw(num_s, den_s, sample_time_s)
    A = den_d / den_d[0]
    full = num_d / den_d[0]
    # The ZOH numerator starts with a structural zero: it is the u(t-1) of A y(t) = B u(t-1).
    if abs(full[0]) > 1e-9 * max(1.0, float(np.max(np.abs(full)))):
        msg = 'zoh_discretize: the continuous transfer function must be strictly proper'
        raise ValueError(msg)
    B = trim(full[1:], atol=atol)
    return trim(A, atol=atol), shift(B, d_whole)


def _zoh_raw(num_s: Sequence[float], den_s: Sequence[float], dt: float) -> tuple[Poly, Poly]:

    from scipy import signal  # noqa: PLC0415 - lazy: 0.6 s at import, nodes start faster

    num_d, den_d, _ = signal.cont2discrete((list(num_s), list(den_s)), dt, method='zoh')
    num = np.atleast_1d(np.squeeze(np.asarray(num_d, dtype=float)))
    den = np.asarray(den_d, dtype=float).ravel()
    n = max(num.size, den.size)
    # Align on the highest power of z: equal-length descending-z arrays are the ascending
    # q^-1 arrays of the same rational function.
    return np.concatenate([np.zeros(n - num.size), num]), pad(den, n)


# ------------------------------------------------------------------------------------------
# Parsing the thesis notation.

_TOKEN = re.compile(
    r'\s*(?:(?P<num>\d+\.?\d*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?)'
    r'|(?P<q>[qz]\s*\^\s*(?:\(\s*-\s*(?P<qexp2>\d+)\s*\)|-\s*(?P<qexp>\d+))|[qz]-1|[qz]\^?-?\s*)'
    r'|(?P<op>[-+*/()^]))'
)


def parse_poly(text: str | float | Sequence[float], *, name: str = 'polynomial') -> Poly:
    """Parse the thesis notation or a coefficient list into a polynomial.

    Accepted forms: ``'1,-0.8'`` and ``'[1, -0.8]'`` (coefficients of q^0, q^-1, ...),
    ``'(1-0.8q^-1)^2'``, ``'1 - 1.5q^-1 + 0.7q^-2'``, ``'(1-.9q^-1)(1-.8q^-1)'``,
    ``'(1 - .8q^-1)/.2'`` (division by a constant), ``'5 - 4z^-1'`` (z^-1 is read as q^-1),
    a number, or a sequence of numbers.

    Raises
    ------
    ValueError
        If the text is not a polynomial in q^-1; the message names ``name`` and the text.
    """
    if not isinstance(text, str):
        return as_poly(text, name=name)
    stripped = text.strip()
    if not stripped:
        msg = f'{name}: empty polynomial text'
        raise ValueError(msg)
    if ',' in stripped or stripped.startswith('['):
        body = stripped.strip('[]() ')
        try:
            values = [float(v) for v in body.replace(';', ',').split(',') if v.strip()]
        except ValueError:
            msg = f'{name}: cannot read coefficient list {text!r}; expected numbers such as 1,-0.8'
            raise ValueError(msg) from None
        return as_poly(values, name=name)
    parser = _Parser(stripped, name)
    return as_poly(trim(parser.parse()), name=name)


class _Parser:
    """Recursive descent: expr := term (+|- term)*; term := power ([*|/] power)*."""

    def __init__(self, text: str, name: str) -> None:
        self.text = text
        self.name = name
        self.tokens = self._tokenize(text)
        self.pos = 0

    def _error(self, why: str) -> ValueError:
        return ValueError(
            f'{self.name}: cannot parse {self.text!r} as a polynomial in q^-1: {why}'
        )

    def _tokenize(self, text: str) -> list[tuple[str, str]]:
        tokens: list[tuple[str, str]] = []
        pos = 0
        while pos < len(text):
            if text[pos].isspace():
                pos += 1
                continue
            m = _TOKEN.match(text, pos)
            if m is None or m.end() == pos:
                raise self._error(f'unexpected {text[pos:]!r}')
            if m.group('num') is not None:
                tokens.append(('num', m.group('num')))
            elif m.group('q') is not None:
                exp = m.group('qexp') or m.group('qexp2')
                if exp is None:
                    raw = m.group('q').replace(' ', '')
                    if raw in ('q-1', 'z-1'):
                        exp = '1'
                    else:
                        raise self._error(f'{raw!r} needs a negative integer power such as q^-1')
                tokens.append(('q', exp))
            else:
                tokens.append(('op', m.group('op')))
            pos = m.end()
        return tokens

    def _peek(self) -> tuple[str, str] | None:
        return self.tokens[self.pos] if self.pos < len(self.tokens) else None

    def _take(self) -> tuple[str, str]:
        tok = self._peek()
        if tok is None:
            raise self._error('unexpected end')
        self.pos += 1
        return tok

    def parse(self) -> Poly:
        value = self._expr()
        if self._peek() is not None:
            raise self._error(f'unexpected {self._peek()[1]!r}')  # type: ignore[index]
        return value

    def _expr(self) -> Poly:
        tok = self._peek()
        sign = 1.0
        if tok is not None and tok == ('op', '-'):
            self._take()
            sign = -1.0
        elif tok is not None and tok == ('op', '+'):
            self._take()
        value = sign * self._term()
        while (tok := self._peek()) is not None and tok[0] == 'op' and tok[1] in '+-':
            self._take()
            other = self._term()
            value = add(value, other) if tok[1] == '+' else sub(value, other)
        return value

    def _term(self) -> Poly:
        value = self._power()
        while (tok := self._peek()) is not None and (
            tok[0] in ('num', 'q') or tok[1] in ('*', '/', '(')
        ):
            if tok == ('op', '/'):
                self._take()
                divisor = self._power()
                if trim(divisor).size != 1:
                    raise self._error('division is only by a constant')
                if divisor[0] == 0.0:
                    raise self._error('division by zero')
                value = value / divisor[0]
                continue
            if tok == ('op', '*'):
                self._take()
            value = mul(value, self._power())
        return value

    def _power(self) -> Poly:
        base = self._atom()
        tok = self._peek()
        if tok == ('op', '^'):
            self._take()
            kind, text = self._take()
            if kind != 'num' or not text.isdigit():
                raise self._error(f'exponent must be a non-negative integer, got {text!r}')
            if degree(base) * int(text) > MAX_PARSED_DEGREE:
                raise self._error(f'degree above {MAX_PARSED_DEGREE} (power {text})')
            base = power(base, int(text))
        return base

    def _atom(self) -> Poly:
        kind, text = self._take()
        nxt = self._peek()
        delay = text if kind == 'q' else nxt[1] if kind == 'num' and nxt and nxt[0] == 'q' else '0'
        if int(delay) > MAX_PARSED_DEGREE:
            raise self._error(f'degree above {MAX_PARSED_DEGREE} (q^-{delay})')
        if kind == 'num':
            coeff = float(text)
            nxt = self._peek()
            if nxt is not None and nxt[0] == 'q':
                self._take()
                return shift(np.array([coeff]), int(nxt[1]))
            return np.array([coeff])
        if kind == 'q':
            return shift(np.array([1.0]), int(text))
        if text == '(':
            value = self._expr()
            close = self._take()
            if close != ('op', ')'):
                raise self._error('missing )')
            return value
        raise self._error(f'unexpected {text!r}')


def format_poly(p: Poly, *, digits: int = 4) -> str:
    """Render ``p`` in the thesis notation, for example ``1 - 0.8q^-1``."""
    parts: list[str] = []
    for i, c in enumerate(p):
        if c == 0.0 and p.size > 1:
            continue
        mag = f'{abs(c):.{digits}g}'
        term = mag if i == 0 else (f'q^-{i}' if mag == '1' else f'{mag}q^-{i}')
        if not parts:
            parts.append(('-' if c < 0 else '') + term)
        else:
            parts.append(('- ' if c < 0 else '+ ') + term)
    return ' '.join(parts) if parts else '0'
