# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
# ruff: noqa: PLC0415  (rclpy is imported lazily: gpc-ros must start without the ROS wheels)
"""``gpc-ros param list|get|set|dump NODE ...``: what ``ros2 param`` gives, for pip installs.

``set`` reads each value as YAML (``0.5``, ``[a, b]``, ``true``) and coerces it to the declared
type where that is lossless (an integer for a double, any text for a string parameter); a
rejected set prints the node's reason and exits 1. ``dump`` prints a params file
(``/node: ros__parameters: ...``). Runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless
the variable is set.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from typing import Any

import yaml

_HELP = 'list, get, set or dump the parameters of a running node'


def register(subparsers: Any) -> None:
    """Add ``param`` with its four actions to the ``gpc-ros`` parser."""
    parser = subparsers.add_parser('param', help=_HELP, description=_HELP)
    parser.add_argument('--timeout', type=float, default=5.0, help='seconds to find the node')
    actions = parser.add_subparsers(dest='action', metavar='ACTION', required=True)
    actions.add_parser('list', help='parameter names').add_argument('node')
    get = actions.add_parser('get', help='values as YAML')
    get.add_argument('node')
    get.add_argument('names', nargs='+')
    put = actions.add_parser('set', help='set NAME VALUE pairs (one by one)')
    put.add_argument('node')
    put.add_argument('pairs', nargs='+', metavar='NAME VALUE')
    dump = actions.add_parser('dump', help='a params file of every parameter')
    dump.add_argument('node')
    parser.set_defaults(func=run)


def _environment() -> None:
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if 'ROS_LOG_DIR' not in os.environ and 'HOME' not in os.environ:
        os.environ['ROS_LOG_DIR'] = tempfile.mkdtemp(prefix='gpc_ros_roslog_')


def _coerce(text: str, ros_type: int) -> Any:
    from rcl_interfaces.msg import ParameterType

    value = yaml.safe_load(text)
    if ros_type == ParameterType.PARAMETER_STRING:
        return text
    if ros_type == ParameterType.PARAMETER_DOUBLE and isinstance(value, int):
        return float(value)
    if ros_type == ParameterType.PARAMETER_DOUBLE_ARRAY and isinstance(value, list):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    if ros_type == ParameterType.PARAMETER_STRING_ARRAY and isinstance(value, list):
        return [str(v) for v in value]
    return value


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
        response = call(client.get_parameters(list(names)))
        values = dict(zip(names, response.values, strict=True))
        if args.action == 'set':
            parameters = [
                Parameter(name, value=_coerce(text, values[name].type))
                for name, text in zip(args.pairs[0::2], args.pairs[1::2], strict=True)
            ]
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
