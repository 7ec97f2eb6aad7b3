"""``gpc-ros identify``: open-loop identification of any simulated plant (thesis 5.3.2).

The plant is excited by a PRBS (a 9-bit maximal-length sequence, x^9 + x^5 + 1, 511 samples
per period as in 5.3.2) or by an input read from a file, and the recursive estimator of
:mod:`gpc_ros.estimation` runs over the record. The final estimates are printed.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from typing import Any

import numpy as np
import numpy.typing as npt

from gpc_ros.cli.main import UsageError
from gpc_ros.core.poly import format_poly, parse_poly
from gpc_ros.estimation.batch import batch_least_squares, identify, regression_data
from gpc_ros.estimation.config import EstimatorConfig
from plant_sim import make_plant
from plant_sim.linear import Prbs, PrbsConfig

AUTO_KAPPA = 0.3
"""``--trace auto`` sets tr_0 = AUTO_KAPPA / mean(φᵀφ): the regressor power of Δ/C_e-filtered
data differs by orders of magnitude between filters, so one fixed trace forgets far too fast
for one filter and too slowly for another. 0.3 reproduces the pattern of Tables 5.5-5.7 (the
thesis does not give its trace)."""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        'identify',
        help='open-loop identification of a simulated plant',
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        '--plant', required=True, help='plant name: A..F, C_time_varying, stirred_tank, tanks'
    )
    p.add_argument('--na', type=int, default=1, help='order of A (default 1)')
    p.add_argument('--nb', type=int, default=0, help='order of B, dead time included (default 0)')
    p.add_argument('--ce', default='1', help="regressor filter C_e, e.g. '(1-0.9q^-1)^2'")
    p.add_argument('--method', choices=('rls', 'els'), default='rls')
    p.add_argument('--nc', type=int, default=0, help='order of C_hat for ELS')
    p.add_argument(
        '--trace',
        default='auto',
        help=f"constant covariance trace tr_0, or 'auto' (default): {AUTO_KAPPA}/mean(phi'phi)",
    )
    p.add_argument('--forgetting-min', type=float, default=0.5)
    p.add_argument(
        '--prbs', type=int, default=511, metavar='LENGTH', help='samples of PRBS (default 511)'
    )
    p.add_argument('--amplitude', type=float, default=1.0, help='PRBS amplitude (default 1)')
    p.add_argument(
        '--offset', type=float, default=None, help="PRBS mean (default: the plant's initial u)"
    )
    p.add_argument('--clock', type=int, default=1, help='samples per PRBS bit (default 1)')
    p.add_argument('--seed', type=int, default=1, help='PRBS register seed 1..511')
    p.add_argument(
        '--input', dest='input_file', default=None, help='input sequence file, one value a line'
    )
    p.add_argument('--noise', type=float, default=None, help='measurement noise std')
    p.add_argument('--batch', action='store_true', help='also print the batch LS fit')
    p.add_argument('--json', action='store_true', help='print JSON with A, B (and C)')
    p.set_defaults(func=run)


def _input_sequence(args: argparse.Namespace, u0: float) -> npt.NDArray[np.float64]:
    if args.input_file is not None:
        try:
            u = np.loadtxt(args.input_file, dtype=float, ndmin=1)
        except (OSError, ValueError) as exc:
            msg = f'--input: cannot read {args.input_file!r}: {exc}'
            raise UsageError(msg) from None
        if u.size < 2 or not np.all(np.isfinite(u)):
            msg = f'--input: need at least 2 finite values, got {u.size} from {args.input_file!r}'
            raise UsageError(msg)
        return np.asarray(u, dtype=float)
    if args.prbs < 2:
        msg = f'--prbs: need at least 2 samples, got {args.prbs}'
        raise UsageError(msg)
    offset = u0 if args.offset is None else args.offset
    try:
        config = PrbsConfig(
            amplitude=args.amplitude,
            clock_period_samples=args.clock,
            seed=args.seed,
            offset=offset,
        )
    except ValueError as exc:
        msg = f'--amplitude/--clock/--seed/--offset: {exc}'
        raise UsageError(msg) from None
    return Prbs(config).generate(args.prbs)


def _trace(
    text: str,
    u: npt.NDArray[np.float64],
    y: npt.NDArray[np.float64],
    config: EstimatorConfig,
    u_previous: float,
) -> float:
    if text != 'auto':
        try:
            return float(text)
        except ValueError:
            msg = f"--trace: need a number or 'auto', got {text!r}"
            raise UsageError(msg) from None
    Phi, _ = regression_data(u, y, replace(config, method='rls', nc=0), u_previous=u_previous)
    power = float(np.mean(np.sum(Phi * Phi, axis=1)))
    if not power > 0:
        msg = "--trace: 'auto' needs an input that excites the plant (phi is zero)"
        raise UsageError(msg)
    return AUTO_KAPPA / power


def run(args: argparse.Namespace) -> int:
    try:
        config = EstimatorConfig(
            na=args.na,
            nb=args.nb,
            C_e=tuple(parse_poly(args.ce, name='--ce').tolist()),
            method=args.method,
            nc=args.nc,
            forgetting_min=args.forgetting_min,
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    settings: dict[str, object] = {}
    if args.noise is not None:
        settings['noise_std'] = args.noise
    try:
        plant = make_plant(args.plant, **settings)
    except ValueError as exc:
        msg = f'--plant: {exc}'
        raise UsageError(msg) from None
    first = plant.reset()
    u = _input_sequence(args, first.u_applied)
    y = np.empty(u.size)
    y[0] = first.y
    for t in range(u.size - 1):
        y[t + 1] = plant.step(float(u[t])).y  # y(t+1) follows u(t) held over sample t
    trace = _trace(args.trace, u, y, config, first.u_applied)
    try:
        config = replace(config, trace=trace)
    except ValueError as exc:
        msg = f'--trace: {exc}'
        raise UsageError(msg) from None
    result = identify(u, y, config, u_previous=first.u_applied)
    est = result.final
    a1, b1 = float(np.sum(est.A)), float(np.sum(est.B))
    gain = b1 / a1 if abs(a1) > 1e-12 else math.inf
    out: dict[str, object] = {
        'plant': args.plant,
        'samples': int(u.size),
        'A': est.A.tolist(),
        'B': est.B.tolist(),
        'C': est.C.tolist(),
        'static_gain': gain,
        'prediction_error_var': float(np.var([e.prediction_error for e in result.estimates])),
        'accepted': est.accepted,
        'reason': est.reason,
        'trace': trace,
    }
    batch_text = ''
    if args.batch:
        fit = batch_least_squares(
            u, y, replace(config, method='rls', nc=0), u_previous=first.u_applied
        )
        out['batch'] = {
            'A': fit.model.A.tolist(),
            'B': fit.model.B.tolist(),
            'residual_rms': fit.residual_rms,
        }
        batch_text = f'  batch A = {format_poly(fit.model.A)}, B = {format_poly(fit.model.B)}'
    if args.json:
        print(json.dumps(out))
        return 0
    print(
        f'plant {args.plant}: {u.size} samples, na={args.na} nb={args.nb} '
        f'C_e={format_poly(parse_poly(args.ce))} method={args.method}'
    )
    print(f'  A     = {format_poly(est.A)}')
    print(f'  B     = {format_poly(est.B)}')
    if args.method == 'els':
        print(f'  C     = {format_poly(est.C)}')
    print(f'  K_p   = {gain:.4g}   (B(1)/A(1)), trace {trace:.4g}')
    if batch_text:
        print(batch_text)
    if not est.accepted:
        print(f'  last update rejected: {est.reason}')
    return 0
