# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
# ruff: noqa: PLC0415  (rclpy is imported lazily: gpc-ros must start without the ROS wheels)
"""``gpc-ros param list|get|set|dump NODE ...``: what ``ros2 param`` gives, for pip installs.

``set`` reads each value as YAML (``0.5``, ``[a, b]``, ``true``) and coerces it to the declared
type where that is lossless (an integer for a double, any text for a string parameter); any
other type mismatch (``true`` for a double) is refused with the parameter's type before anything
is sent, and a set the node rejects prints the node's reason; both exit 1. A name the node does
not have is refused with the close names it does have. ``--timeout`` may stand anywhere on the
line. ``dump`` prints a params file
(``/node: ros__parameters: ...``). Runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless
the variable is set.
"""

from __future__ import annotations

import argparse
import difflib
import os
import sys
import tempfile
from typing import Any

import yaml

_HELP = 'list, get, set or dump the parameters of a running node'


_TIMEOUT_HELP = 'seconds to find the node (default 5)'


def register(subparsers: Any) -> None:
    """Add ``param`` with its four actions to the ``gpc-ros`` parser."""
    parser = subparsers.add_parser('param', help=_HELP, description=_HELP)
    parser.add_argument('--timeout', type=float, default=5.0, help=_TIMEOUT_HELP)
    # Each action takes --timeout too (before, between or after its words); SUPPRESS keeps the
    # value given before the action when the action's own is absent.
    options = argparse.ArgumentParser(add_help=False)
    options.add_argument('--timeout', type=float, default=argparse.SUPPRESS, help=_TIMEOUT_HELP)
    actions = parser.add_subparsers(dest='action', metavar='ACTION', required=True)
    actions.add_parser('list', help='parameter names', parents=[options]).add_argument('node')
    get = actions.add_parser('get', help='values as YAML', parents=[options])
    get.add_argument('node')
    get.add_argument('names', nargs='+')
    put = actions.add_parser('set', help='set NAME VALUE pairs (one by one)', parents=[options])
    put.add_argument('node')
    put.add_argument('pairs', nargs='+', metavar='NAME VALUE')
    dump = actions.add_parser('dump', help='a params file of every parameter', parents=[options])
    dump.add_argument('node')
    parser.set_defaults(func=run)


def _environment() -> None:
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if 'ROS_LOG_DIR' not in os.environ and 'HOME' not in os.environ:
        os.environ['ROS_LOG_DIR'] = tempfile.mkdtemp(prefix='gpc_ros_roslog_')


class _TypeMismatchError(Exception):
    """A value whose YAML type the parameter's declared type cannot take losslessly."""


def _type_name(ros_type: int) -> str:
    from rcl_interfaces.msg import ParameterType

    names = {
        ParameterType.PARAMETER_NOT_SET: 'not set',
        ParameterType.PARAMETER_BOOL: 'bool',
        ParameterType.PARAMETER_INTEGER: 'integer',
        ParameterType.PARAMETER_DOUBLE: 'double',
        ParameterType.PARAMETER_STRING: 'string',
        ParameterType.PARAMETER_BYTE_ARRAY: 'byte array',
        ParameterType.PARAMETER_BOOL_ARRAY: 'bool array',
        ParameterType.PARAMETER_INTEGER_ARRAY: 'integer array',
        ParameterType.PARAMETER_DOUBLE_ARRAY: 'double array',
        ParameterType.PARAMETER_STRING_ARRAY: 'string array',
    }
    return names.get(ros_type, f'type {ros_type}')


def _integer(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _double(value: Any) -> float:
    """``value`` as a double: a float, or an integer (lossless); a bool is not a number here."""
    if isinstance(value, float) or _integer(value):
        return float(value)
    if isinstance(value, str):
        try:
            return float(value)  # 'nan', 'inf' (YAML reads only '.nan', '.inf' as floats)
        except ValueError:
            pass
    raise _TypeMismatchError


def _coerce(text: str, ros_type: int) -> Any:
    """The YAML value of ``text`` as the declared ``ros_type``; raises
    :class:`_TypeMismatchError` for a value of another type (a bool for a double, ...)."""
    from rcl_interfaces.msg import ParameterType

    if ros_type == ParameterType.PARAMETER_STRING:
        return text
    value = yaml.safe_load(text)
    if ros_type == ParameterType.PARAMETER_NOT_SET:
        return value
    if ros_type == ParameterType.PARAMETER_DOUBLE:
        return _double(value)
    if ros_type == ParameterType.PARAMETER_INTEGER and _integer(value):
        return value
    if ros_type == ParameterType.PARAMETER_BOOL and isinstance(value, bool):
        return value
    if not isinstance(value, list):
        raise _TypeMismatchError
    if ros_type == ParameterType.PARAMETER_STRING_ARRAY:
        return [str(v) for v in value]
    if ros_type == ParameterType.PARAMETER_DOUBLE_ARRAY:
        return [_double(v) for v in value]
    if ros_type == ParameterType.PARAMETER_INTEGER_ARRAY and all(_integer(v) for v in value):
        return value
    if ros_type == ParameterType.PARAMETER_BOOL_ARRAY and all(isinstance(v, bool) for v in value):
        return value
    raise _TypeMismatchError


def _unknown(target: str, names: list[str], known: list[str]) -> str | None:
    """The error for the first of ``names`` the node does not have, with its close names."""
    for name in names:
        if name not in known:
            # cutoff 0.5: a one-character slip in a two-character name (n3 for n2) is 0.5
            close = difflib.get_close_matches(name, known, n=5, cutoff=0.5)
            hint = f'; close names: {", ".join(close)}' if close else ''
            return f'node {target} has no parameter {name!r}{hint}'
    return None


def run(args: argparse.Namespace) -> int:
    """Run one ``param`` action; returns the exit code."""
    _environment()
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from gpc_ros.nodes.param_tools import params_yaml, to_python

    target = '/' + args.node.lstrip('/')
    context = Context()
    rclpy.init(context=context, args=['--ros-args', '--disable-external-lib-logs'])
    node = Node(f'gpc_ros_param_cli_{os.getpid()}', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        client = AsyncParameterClient(node, target)
        if not client.wait_for_services(timeout_sec=args.timeout):
            print(f'gpc-ros param: node {target} not found', file=sys.stderr)
            return 1

        def call(future: Any) -> Any:
            executor.spin_until_future_complete(future, timeout_sec=args.timeout)
            if not future.done():
                msg = f'no answer from {target} within {args.timeout} s'
                raise TimeoutError(msg)
            return future.result()

        if args.action in ('list', 'dump'):
            names = sorted(call(client.list_parameters()).result.names)
            if args.action == 'list':
                print('\n'.join(names))
                return 0
        else:
            names = args.names if args.action == 'get' else args.pairs[0::2]
            if args.action == 'set' and len(args.pairs) % 2:
                print('gpc-ros param set: give NAME VALUE pairs', file=sys.stderr)
                return 2
            known = sorted(call(client.list_parameters()).result.names)
            error = _unknown(target, names, known)
            if error is not None:
                print(f'gpc-ros param {args.action}: {error}', file=sys.stderr)
                return 1
        response = call(client.get_parameters(list(names)))
        values = dict(zip(names, response.values, strict=True))
        if args.action == 'set':
            parameters = []
            for name, text in zip(args.pairs[0::2], args.pairs[1::2], strict=True):
                try:
                    parameters.append(Parameter(name, value=_coerce(text, values[name].type)))
                except _TypeMismatchError:
                    kind = _type_name(values[name].type)
                    msg = f'{name} is a {kind} parameter; {text!r} is not a {kind}'
                    print(f'gpc-ros param set: {msg}', file=sys.stderr)
                    return 1
            results = call(client.set_parameters(parameters)).results
            failed = 0
            for parameter, result in zip(parameters, results, strict=True):
                if result.successful:
                    print(f'set {parameter.name} = {parameter.value!r}')
                else:
                    failed += 1
                    print(f'rejected {parameter.name}: {result.reason}', file=sys.stderr)
            return 1 if failed else 0
        python = {name: to_python(value) for name, value in values.items()}
        if args.action == 'dump':
            print(params_yaml(target, python), end='')
        else:
            print(yaml.safe_dump(python, sort_keys=False), end='')
        return 0
    except TimeoutError as exc:
        print(f'gpc-ros param: {exc}', file=sys.stderr)
        return 1
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
