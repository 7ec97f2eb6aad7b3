"""``gpc-ros analyze``: closed-loop poles, root loci and Bode magnitudes of a design (chapter 5).

Examples
--------
Table 5.3, last row (DMF on Process C)::

    gpc-ros analyze --plant C --controller gpc --n2 10 --nu 4 --p '1-0.9q^-1' --json

Root locus of λ for Process D under Lambda Weighting, and a Bode plot of G_ud, G_yd::

    gpc-ros analyze --plant D --config lw --sweep lam=0:600:20 --plot locus.png
    gpc-ros analyze --plant C --config dmf --p '1-.8q^-1' --cc '1-.8q^-1' --plot bode.png

Mismatch (5.1.2b): Rohrs' process F with its reduced model::

    gpc-ros analyze --plant F --model-a '1-0.93q^-1' --model-b 0.145 --n2 10 --cc '1-.9q^-1'

With constraints (``--u-min`` .. ``--y-max``, the controller's ``constraints.*``) the loop is
the constrained GPC, a QP each sample with no fixed RST law: what is analysed is the
unconstrained law (the loop while no limit is active), and the output says so.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gpc_ros.cli.analyze_output import (
    _bode_plot,
    _Built,
    _point_report,
    _print_report,
    _print_sweep,
    _Process,
    _root_locus_plot,
    _SweepSpec,
)
from gpc_ros.cli.main import UsageError
from gpc_ros.control.constrained_gpc import GPCConstraints
from gpc_ros.control.control_law import RSTLaw
from gpc_ros.control.gpc import GPCConfig, design_gpc
from gpc_ros.control.gpc_tuning import preset
from gpc_ros.control.pid import PIDConfig, pid_law
from gpc_ros.control.pole_placement import PPConfig, design_pp
from gpc_ros.core.poly import Poly, format_poly, parse_poly
from gpc_ros.sim import analysis

_CONTROLLERS = ('gpc', 'pp', 'pid')
_CONFIGS = ('oh', 'lw', 'dmf')
_MAX_SWEEP_POINTS = 2000
_DEFAULT_SWEEP_POINTS = 21

# Sweepable parameters per controller: name -> (integer?, what it sets).
_SWEEPS: dict[str, dict[str, tuple[bool, str]]] = {
    'gpc': {
        'n1': (True, 'N1'),
        'n2': (True, 'N2'),
        'nu': (True, 'NU'),
        'lam': (False, 'λ (constant)'),
        'lam_rel': (False, 'λ_rel, λ = λ_rel B̂(1)^2'),
        'p1': (False, 'P = (1 - p1 q^-1)/(1 - p1)'),
        'c1': (False, 'C_c = 1 - c1 q^-1'),
    },
    'pp': {
        'p1': (False, 'P = 1 - p1 q^-1'),
        'c1': (False, 'C_c = 1 - c1 q^-1'),
    },
    'pid': {
        'kc': (False, 'K_c'),
        'ti': (False, 'τ_I (s)'),
        'td': (False, 'τ_D (s)'),
    },
}

_CONSTRAINT_OPTIONS = {
    '--u-min': 'constraints.u_min: planned u >= X',
    '--u-max': 'constraints.u_max: planned u <= X',
    '--du-max': 'constraints.du_max: planned |Δu| <= X per sample',
    '--y-min': 'constraints.y_min: predicted y >= X (soft)',
    '--y-max': 'constraints.y_max: predicted y <= X (soft)',
}
"""The constrained GPC's limits (:class:`GPCConstraints`): accepted, named in the output, and
not analysed (a constrained loop has no fixed RST law)."""

UNCONSTRAINED_NOTE = (
    'constraints set ({limits}): the constrained GPC solves a QP each sample and has no fixed '
    'RST law; analysed here: the unconstrained GPC law (the loop while no limit is active)'
)

# Config field named at the start of a ValueError -> the option the user typed.
_OPTION_OF_FIELD = {
    'n1': '--n1',
    'n2': '--n2',
    'nu': '--nu',
    'lam': '--lam',
    'lam_rel': '--lam-rel',
    'P': '--p',
    'C_c': '--cc',
    'fsp_num/fsp_den': '--fsp',
    'fsp_den': '--fsp',
    'K_c': '--kc',
    'kc': '--kc',
    'tau_i_s': '--ti',
    'ti': '--ti',
    'tau_d_s': '--td',
    'td': '--td',
}


def register(subparsers: Any) -> None:
    """Add the ``analyze`` subcommand (called by :func:`gpc_ros.cli.main.build_parser`)."""
    parser = subparsers.add_parser(
        'analyze',
        help='closed-loop poles, root loci and Bode magnitudes of a design (chapter 5)',
        description=(
            'Design a controller for a model and analyse it on the true plant: closed-loop '
            'poles of T A Δ + q^-1 B S (5.1.2), G_ud and G_yd (5.1.3), root loci of one '
            'tuning parameter. Polynomials are in q^-1, in the thesis notation '
            "('1-0.8q^-1', '(1-.9q^-1)^2') or as coefficient lists ('1,-0.8')."
        ),
    )
    plant = parser.add_argument_group('plant and model (A y(t) = B u(t-1))')
    plant.add_argument('--plant', metavar='NAME', help='process A..F of Table 5.1')
    plant.add_argument('--plant-a', metavar='POLY', help='true A (monic)')
    plant.add_argument('--plant-b', metavar='POLY', help='true B (dead time = leading zeros)')
    plant.add_argument('--ts', type=float, metavar='S', help='sample time (default 1, F: 0.1)')
    plant.add_argument('--model-a', metavar='POLY', help='model Â (default: the plant)')
    plant.add_argument('--model-b', metavar='POLY', help='model B̂ (default: the plant)')
    ctrl = parser.add_argument_group('controller')
    ctrl.add_argument('--controller', default='gpc', help='gpc (default), pp or pid')
    ctrl.add_argument('--config', help='GPC configuration oh, lw or dmf (table 4.8)')
    ctrl.add_argument('--n1', type=int, help='minimum output horizon N1')
    ctrl.add_argument('--n2', type=int, help='maximum output horizon N2')
    ctrl.add_argument('--nu', type=int, help='control horizon NU')
    ctrl.add_argument('--lam', type=float, help='control weighting λ')
    ctrl.add_argument('--lam-rel', type=float, help='λ_rel, λ = λ_rel B̂(1)^2 (4.3.9)')
    ctrl.add_argument('--p', metavar='POLY', help='GPC: P (normalised to P(1) = 1); PP: P')
    ctrl.add_argument('--cc', metavar='POLY', help='controller design polynomial C_c')
    ctrl.add_argument('--fsp', metavar='POLY', help="setpoint prefilter, e.g. '.2/(1-.8q^-1)'")
    ctrl.add_argument('--kc', type=float, help='PID gain K_c')
    ctrl.add_argument('--ti', type=float, help='PID integral time τ_I (s)')
    ctrl.add_argument('--td', type=float, help='PID derivative time τ_D (s)')
    limits = parser.add_argument_group(
        'constraints (GPC: constraints.*; the unconstrained law is what is analysed)'
    )
    for option, what in _CONSTRAINT_OPTIONS.items():
        limits.add_argument(option, type=float, metavar='X', help=what)
    out = parser.add_argument_group('analysis and output')
    out.add_argument(
        '--sweep',
        metavar='NAME=FROM:TO[:STEP]',
        help='root locus of one parameter (gpc: n1 n2 nu lam lam_rel p1 c1; pp: p1 c1; '
        f'pid: kc ti td); without STEP, {_DEFAULT_SWEEP_POINTS} points (integers: step 1)',
    )
    out.add_argument('--json', action='store_true', help='print the result as JSON')
    out.add_argument('--plot', metavar='FILE.png', help='root locus (sweep) or Bode magnitude')
    parser.set_defaults(func=run)


# ------------------------------------------------------------------------------------------
# Parsing.


def _poly(text: str, option: str) -> Poly:
    try:
        return parse_poly(text, name=option)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


_RATIO = re.compile(r'^(?P<num>.*\S)\s*/\s*\((?P<den>[^()]*)\)\s*$')


def _ratio(text: str, option: str) -> tuple[Poly, Poly]:
    """``NUM`` or ``NUM/(DEN)`` (the thesis writes prefilters as ``.2/(1-.8q^-1)``)."""
    m = _RATIO.match(text.strip())
    if m is not None:
        den = _poly(m.group('den'), option)
        if den.size > 1:
            return _poly(m.group('num'), option), den
    return _poly(text, option), np.array([1.0])


def _plant(args: argparse.Namespace) -> _Process:
    if args.plant is not None and (args.plant_a is not None or args.plant_b is not None):
        msg = '--plant: give either --plant NAME or --plant-a and --plant-b, not both'
        raise UsageError(msg)
    if args.plant is not None:
        try:
            A, B, ts = analysis.thesis_process(args.plant)
        except ValueError:
            names = ', '.join(analysis.THESIS_PROCESSES)
            msg = f'--plant: unknown process {args.plant!r}; choose one of {names}'
            raise UsageError(msg) from None
        label = f'Process {args.plant.strip().upper()}'
    elif args.plant_a is not None and args.plant_b is not None:
        A = _poly(args.plant_a, '--plant-a')
        B = _poly(args.plant_b, '--plant-b')
        ts = 1.0
        label = f'({format_poly(B)})/({format_poly(A)})'
    else:
        msg = '--plant: name a process of Table 5.1 (A..F) or give both --plant-a and --plant-b'
        raise UsageError(msg)
    if args.ts is not None:
        if not (math.isfinite(args.ts) and args.ts > 0):
            msg = f'--ts: the sample time must be a positive number, got {args.ts!r}'
            raise UsageError(msg)
        ts = float(args.ts)
    _check_monic(A, '--plant-a')
    _check_b(B, '--plant-b')
    return _Process(A=A, B=B, sample_time_s=ts, label=label)


def _check_monic(A: Poly, option: str) -> None:
    if abs(A[0] - 1.0) > 1e-12:
        msg = f'{option}: A must be monic (leading coefficient 1), got {format_poly(A)}'
        raise UsageError(msg)


def _check_b(B: Poly, option: str) -> None:
    if not np.any(B != 0.0):
        msg = f'{option}: B must not be zero, got {format_poly(B)}'
        raise UsageError(msg)


def _model(args: argparse.Namespace, plant: _Process) -> tuple[Poly, Poly]:
    A = plant.A if args.model_a is None else _poly(args.model_a, '--model-a')
    B = plant.B if args.model_b is None else _poly(args.model_b, '--model-b')
    _check_monic(A, '--model-a')
    _check_b(B, '--model-b')
    return A, B


def _sweep_spec(text: str, controller: str) -> _SweepSpec:
    allowed = _SWEEPS[controller]
    name, sep, rng = text.partition('=')
    name = name.strip().lower()
    if not sep or name not in allowed:
        msg = (
            f'--sweep: expected NAME=FROM:TO[:STEP] with NAME one of '
            f'{", ".join(allowed)} for --controller {controller}, got {text!r}'
        )
        raise UsageError(msg)
    integer = allowed[name][0]
    parts = rng.split(':')
    try:
        numbers = [float(p) for p in parts]
    except ValueError:
        numbers = []
    if len(numbers) not in (2, 3) or not all(math.isfinite(x) for x in numbers):
        msg = f'--sweep: expected NAME=FROM:TO[:STEP] with numbers, got {text!r}'
        raise UsageError(msg)
    start, stop = numbers[0], numbers[1]
    step = numbers[2] if len(numbers) == 3 else None
    if stop < start:
        msg = f'--sweep: FROM must not exceed TO, got {text!r}'
        raise UsageError(msg)
    if step is not None and not step > 0:
        msg = f'--sweep: STEP must be positive, got {text!r}'
        raise UsageError(msg)
    if integer:
        if any(x != int(x) for x in numbers):
            msg = f'--sweep: {name} takes integer values, got {text!r}'
            raise UsageError(msg)
        values = [float(v) for v in range(int(start), int(stop) + 1, int(step or 1))]
    elif step is None:
        values = np.linspace(start, stop, _DEFAULT_SWEEP_POINTS).tolist()
    else:
        count = math.floor((stop - start) / step + 1e-9) + 1
        if count > _MAX_SWEEP_POINTS:
            msg = f'--sweep: at most {_MAX_SWEEP_POINTS} points, got {count} from {text!r}'
            raise UsageError(msg)
        values = [start + i * step for i in range(count)]
    if len(values) > _MAX_SWEEP_POINTS:
        msg = f'--sweep: at most {_MAX_SWEEP_POINTS} points, got {len(values)} from {text!r}'
        raise UsageError(msg)
    return _SweepSpec(name=name, values=values, integer=integer)


def _option_error(exc: ValueError) -> UsageError:
    """Name the option behind a config validation error (``'n2: ...'`` -> ``'--n2: ...'``)."""
    text = str(exc)
    head, sep, rest = text.partition(': ')
    if sep and head in _OPTION_OF_FIELD:
        return UsageError(f'{_OPTION_OF_FIELD[head]}: {rest}')
    return UsageError(text)


# ------------------------------------------------------------------------------------------
# Controllers.


def _reject(args: argparse.Namespace, controller: str, options: Sequence[str]) -> None:
    for option in options:
        if getattr(args, option.lstrip('-').replace('-', '_')) is not None:
            msg = f'{option}: not a setting of --controller {controller}'
            raise UsageError(msg)


def _constraints(args: argparse.Namespace) -> GPCConstraints:
    """The limits of ``--u-min`` .. ``--y-max`` (unset: the defaults, no limit)."""
    values = {
        option[2:].replace('-', '_'): getattr(args, option[2:].replace('-', '_'))
        for option in _CONSTRAINT_OPTIONS
    }
    try:
        return GPCConstraints(**{k: v for k, v in values.items() if v is not None})
    except ValueError as exc:
        text = str(exc)
        for option in _CONSTRAINT_OPTIONS:  # 'constraints.u_min: ...' -> '--u-min: ...'
            text = text.replace(f'constraints.{option[2:].replace("-", "_")}', option)
        raise UsageError(text) from None


def _limits_text(constraints: GPCConstraints) -> str:
    """``u_max = 100, du_max = 4``: the limits that are set."""
    names = [option[2:].replace('-', '_') for option in _CONSTRAINT_OPTIONS]
    return ', '.join(
        f'{name} = {getattr(constraints, name):g}'
        for name in names
        if math.isfinite(getattr(constraints, name))
    )


def _gpc(args: argparse.Namespace, A: Poly, B: Poly, ts: float) -> _Built:
    _reject(args, 'gpc', ('--kc', '--ti', '--td'))
    constraints = _constraints(args)
    P = None if args.p is None else _poly(args.p, '--p')
    C_c = np.array([1.0]) if args.cc is None else _poly(args.cc, '--cc')
    fsp_num, fsp_den = (
        (np.array([1.0]), np.array([1.0])) if args.fsp is None else _ratio(args.fsp, '--fsp')
    )
    common: dict[str, Any] = {
        'C_c': C_c,
        'fsp_num': fsp_num,
        'fsp_den': fsp_den,
        'sample_time_s': ts,
    }
    try:
        if args.config is not None:
            configuration = args.config.strip().lower()
            if configuration not in _CONFIGS:
                msg = f'--config: must be one of {", ".join(_CONFIGS)}, got {args.config!r}'
                raise UsageError(msg)
            nonzero = np.flatnonzero(B)
            config = preset(
                configuration,
                na=A.size - 1,
                nb=B.size - 1,
                dead_time=int(nonzero[0]) if nonzero.size else 0,
                n2=args.n2,
                lam_rel=args.lam_rel,
                model=(A, B),
                P=P,
                **common,
            )
            overrides: dict[str, Any] = {}
            if args.n1 is not None:
                overrides['n1'] = args.n1
            if args.nu is not None:
                overrides['nu'] = args.nu
            if args.lam is not None:
                overrides.update(lam=args.lam, lam_rel=None)
            if args.n2 is not None:
                overrides['n2'] = args.n2
            config = dataclasses.replace(config, **overrides)
        else:
            config = GPCConfig(
                n1=1 if args.n1 is None else args.n1,
                n2=10 if args.n2 is None else args.n2,
                nu=1 if args.nu is None else args.nu,
                lam=0.0 if args.lam is None else args.lam,
                lam_rel=args.lam_rel,
                P=np.array([1.0]) if P is None else P,
                **common,
            )
    except ValueError as exc:
        raise _option_error(exc) from None

    def design(**kwargs: float) -> RSTLaw:
        changes: dict[str, Any] = {}
        for name, value in kwargs.items():
            if name in ('n1', 'n2', 'nu'):
                changes[name] = int(value)
            elif name == 'lam':
                changes.update(lam=float(value), lam_rel=None)
            elif name == 'lam_rel':
                changes['lam_rel'] = float(value)
            elif name == 'p1':
                changes['P'] = np.array([1.0, -float(value)])
            elif name == 'c1':
                changes['C_c'] = np.array([1.0, -float(value)])
        return design_gpc(A, B, dataclasses.replace(config, **changes)).law

    try:
        result = design_gpc(A, B, config)
    except ValueError as exc:
        raise _option_error(exc) from None
    return _Built(
        law=result.law,
        names=analysis.RST_NAMES,
        design=design,
        lam=result.lam,
        lam_start=result.lam_start,
        extra={'condition': result.condition},
        constraints=constraints,
    )


def _pp(args: argparse.Namespace, A: Poly, B: Poly, ts: float) -> _Built:
    _reject(
        args,
        'pp',
        (
            '--kc',
            '--ti',
            '--td',
            '--n1',
            '--n2',
            '--nu',
            '--lam',
            '--lam-rel',
            *_CONSTRAINT_OPTIONS,
        ),
    )
    if args.config is not None:
        msg = '--config: the configurations oh, lw and dmf belong to --controller gpc'
        raise UsageError(msg)
    P = np.array([1.0]) if args.p is None else _poly(args.p, '--p')
    C_c = np.array([1.0]) if args.cc is None else _poly(args.cc, '--cc')
    fsp_num, fsp_den = (
        (np.array([1.0]), np.array([1.0])) if args.fsp is None else _ratio(args.fsp, '--fsp')
    )
    try:
        config = PPConfig(P=P, C_c=C_c, fsp_num=fsp_num, fsp_den=fsp_den, sample_time_s=ts)
    except ValueError as exc:
        raise _option_error(exc) from None

    def design(**kwargs: float) -> RSTLaw:
        changes: dict[str, Any] = {}
        if 'p1' in kwargs:
            changes['P'] = np.array([1.0, -float(kwargs['p1'])])
        if 'c1' in kwargs:
            changes['C_c'] = np.array([1.0, -float(kwargs['c1'])])
        return design_pp(A, B, dataclasses.replace(config, **changes)).law

    try:
        result = design_pp(A, B, config)
    except ValueError as exc:
        raise _option_error(exc) from None
    return _Built(
        law=result.law,
        names=analysis.PP_NAMES,
        design=design,
        extra={'condition': result.condition},
    )


def _pid(args: argparse.Namespace, A: Poly, B: Poly, ts: float) -> _Built:
    _reject(
        args,
        'pid',
        (
            '--n1',
            '--n2',
            '--nu',
            '--lam',
            '--lam-rel',
            '--p',
            '--cc',
            '--fsp',
            *_CONSTRAINT_OPTIONS,
        ),
    )
    if args.config is not None:
        msg = '--config: the configurations oh, lw and dmf belong to --controller gpc'
        raise UsageError(msg)
    if args.kc is None or args.ti is None:
        msg = '--kc: --controller pid needs --kc and --ti (and optionally --td)'
        raise UsageError(msg)
    base = {'kc': args.kc, 'ti': args.ti, 'td': 0.0 if args.td is None else args.td}

    def design(**kwargs: float) -> RSTLaw:
        values = {**base, **kwargs}
        config = PIDConfig(
            K_c=float(values['kc']),
            tau_i_s=float(values['ti']),
            tau_d_s=float(values['td']),
            sample_time_s=ts,
        )
        return pid_law(config)

    try:
        law = design()
    except ValueError as exc:
        raise _option_error(exc) from None
    return _Built(law=law, names=analysis.RST_NAMES, design=design)


_BUILDERS: dict[str, Callable[[argparse.Namespace, Poly, Poly, float], _Built]] = {
    'gpc': _gpc,
    'pp': _pp,
    'pid': _pid,
}


# ------------------------------------------------------------------------------------------
# The command.


def run(args: argparse.Namespace) -> int:
    """Execute ``gpc-ros analyze``; returns the exit code."""
    controller = str(args.controller).strip().lower()
    if controller not in _CONTROLLERS:
        msg = f'--controller: must be one of {", ".join(_CONTROLLERS)}, got {args.controller!r}'
        raise UsageError(msg)
    plant = _plant(args)
    A_model, B_model = _model(args, plant)
    spec = None if args.sweep is None else _sweep_spec(args.sweep, controller)
    if args.plot is not None and not str(args.plot).lower().endswith('.png'):
        msg = f'--plot: the file must end in .png, got {args.plot!r}'
        raise UsageError(msg)
    built = _BUILDERS[controller](args, A_model, B_model, plant.sample_time_s)
    extra: dict[str, analysis.JSONValue] = {
        'controller': controller,
        'plant': plant.label,
        'sample_time_s': plant.sample_time_s,
        'model_A': [float(x) for x in A_model],
        'model_B': [float(x) for x in B_model],
        **built.extra,
    }
    note = None
    if built.constraints.active:
        note = UNCONSTRAINED_NOTE.format(limits=_limits_text(built.constraints))
        extra['analysed_law'] = 'unconstrained'
        extra['note'] = note
        if not args.json:
            print(note)
    if spec is None:
        report = analysis.design_report(
            built.law,
            plant.A,
            plant.B,
            model=(A_model, B_model),
            names=built.names,
            lam=built.lam,
            lam_start=built.lam_start,
            extra=extra,
        )
        if args.json:
            print(json.dumps(report))
        else:
            _print_report(built, plant, (A_model, B_model))
        if args.plot is not None:
            _bode_plot(built, plant, args.plot)
        return 0
    result = analysis.sweep(built.design, spec.name, spec.values, A=plant.A, B=plant.B)
    model = (A_model, B_model)
    if args.json:
        print(
            json.dumps(
                [
                    _point_report(p, spec=spec, built=built, plant=plant, model=model, extra=extra)
                    for p in result.points
                ]
            )
        )
    else:
        _print_sweep(result, spec)
    if args.plot is not None:
        _root_locus_plot(result, spec, plant, args.plot)
    return 0
