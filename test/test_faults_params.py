"""Random parameter sets against every node, in-process (Hypothesis).

Each test builds one real node (rclpy in this process, nothing spun) and sends it bursts of
random sets of its own parameters: wrong types, out-of-range and extreme values, NaN and inf,
empty and malformed strings, huge arrays, one at a time and atomically. Asserted:

* no set raises (the node survives every burst);
* every rejection has a reason that names the parameter (except rclpy's own type check,
  ``Wrong parameter type, expected ... got ...``, which runs before the node's callbacks and
  names no parameter: its result is at the parameter's position in the response);
* after every accepted set the node's core is valid and runs: the controller produces a finite
  u within its limits on a fixed model, the estimator a finite model, the plant a finite
  measurement.

Every example starts from the node's start-up state: the parameters an example changed are set
back to their start values after it, and the checks run the core from rest. (Before, the
parameters and the controller's u carried over from example to example, so a failure depended
on the examples before it and Hypothesis could not replay it: ``u = inf after an accepted set``
was "not reproduced". Its cause was in the controller, not only in the carry-over: a gain with
finite law coefficients overflowed u; see test_pid's
test_an_accepted_gain_that_overflows_u_holds_the_output.)

The same sets over DDS against a running stack are in ``test_faults_ros.py``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip('rclpy')

import rclpy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.utilities import try_shutdown

RCLPY_TYPE_CHECK = 'Wrong parameter type'

SPECIAL_FLOATS = [math.nan, math.inf, -math.inf, 0.0, -0.0, 1e308, -1e308, 5e-324, 1e-12]
SPECIAL_TEXT = [
    '',
    ' ',
    'nan',
    'inf',
    '1e309',
    '1, -0.8',
    '(1-0.8q^-1)^2',
    '1 - 1.5q^-1 + 0.7q^-2',
    '0',
    '0, 1',
    'q^-1',
    '1,,2',
    '(((',
    'lockstep',
    'gpc',
    'pp',
    'pid',
    'rls',
    'none',
    'nan, 1',
    '1, ' * 500 + '1',
]


def _floats() -> st.SearchStrategy[float]:
    return st.one_of(
        st.sampled_from(SPECIAL_FLOATS),
        st.floats(allow_nan=True, allow_infinity=True),
        st.floats(-10.0, 10.0),
    )


def _ints() -> st.SearchStrategy[int]:
    return st.one_of(
        st.sampled_from([0, -1, 1, 2, 3, 10**9, -(2**63), 2**63 - 1]),
        st.integers(-1000, 1000),
    )


def _text() -> st.SearchStrategy[str]:
    return st.one_of(st.sampled_from(SPECIAL_TEXT), st.text(max_size=30))


def _values() -> st.SearchStrategy[Any]:
    """Any ROS parameter value: every type, extremes, huge arrays."""
    return st.one_of(
        st.booleans(),
        _ints(),
        _floats(),
        _text(),
        st.lists(_floats(), max_size=8),
        st.lists(st.floats(-1.0, 1.0), min_size=5000, max_size=5000),
        st.lists(_ints(), min_size=1, max_size=8),
        st.lists(_text(), min_size=1, max_size=6),
        st.lists(st.booleans(), min_size=1, max_size=4),
    )


def _value_for(current: Any) -> st.SearchStrategy[Any]:
    """Mostly values of the parameter's own type (to get past rclpy's type check), some of
    any type."""
    if isinstance(current, bool):
        own: st.SearchStrategy[Any] = st.booleans()
    elif isinstance(current, int):
        own = _ints()
    elif isinstance(current, float):
        own = _floats()
    elif isinstance(current, str):
        own = _text()
    elif isinstance(current, list) and current and isinstance(current[0], str):
        own = st.lists(_text(), max_size=5)
    elif isinstance(current, list) and current and isinstance(current[0], int):
        own = st.lists(_ints(), min_size=1, max_size=5)
    else:
        own = st.lists(_floats(), min_size=1, max_size=6)
    near: st.SearchStrategy[Any] = own
    if isinstance(current, float) and not isinstance(current, bool) and math.isfinite(current):
        lo, hi = sorted((current * 0.5, current * 2.0)) if current else (-1.0, 1.0)
        near = st.floats(lo, hi)
    elif isinstance(current, int) and not isinstance(current, bool):
        near = st.integers(current - 2, current + 2)
    return st.one_of(near, near, own, own, _values())


# -- the nodes ------------------------------------------------------------------------------
def _controller_check(node: Any) -> None:
    ctrl = node.controller
    ctrl.reset()  # from rest: the check of one example must not depend on the ones before
    limits = ctrl.config.limits
    if node.settings.controller_type != 'pid':
        ctrl.set_model(np.array([1.0, -0.9]), np.array([0.1, 0.05]))
    for k in range(5):
        u = ctrl.step(1.0, 0.1 * k, u_applied=None)
        assert math.isfinite(u), f'u = {u!r} after an accepted set'
        assert limits.u_min - 1e-9 <= u <= limits.u_max + 1e-9


def _estimator_check(node: Any) -> None:
    node.estimator.reset()
    for k in range(5):
        est = node.estimator.update(0.1 * k, 0.05 * k)
        assert np.all(np.isfinite(est.A)) and np.all(np.isfinite(est.B))


def _plant_check(node: Any) -> None:
    node.sample = node.plant.reset()
    sample = node.plant.step(float(node.sample.u_applied))
    # An injected fault.mode nan/inf corrupts the reading by design (its handling is asserted
    # in test_faults_measurement): then the process behind it must still be finite.
    corrupting = node.get_parameter('fault.mode').value in {'nan', 'inf'}
    if not corrupting:
        assert math.isfinite(sample.y), f'y = {sample.y!r} after an accepted set'
    process = {k: v for k, v in sample.signals.items() if k not in {'y_raw', 'y_rejected'}}
    assert all(math.isfinite(v) for v in process.values()), process
    node.sample = sample


def _no_check(node: Any) -> None:
    del node


def _sampler_check(node: Any) -> None:
    """The outside plant's sampler takes a sample with the new settings."""
    node._publish(0)


def _outside_sim_check(node: Any) -> None:
    """The outside-sim plant steps with the new settings."""
    node._step()


NODES: dict[str, tuple[str, str, list[str], Callable[[Any], None]]] = {
    'plant_stirred_tank': ('plant_node', 'PlantNode', ['-p', 'plant:=stirred_tank'], _plant_check),
    'plant_C': ('plant_node', 'PlantNode', ['-p', 'plant:=C'], _plant_check),
    'plant_tanks': ('plant_node', 'PlantNode', ['-p', 'plant:=tanks'], _plant_check),
    'controller_gpc': ('controller_node', 'ControllerNode', [], _controller_check),
    'controller_pp': (
        'controller_node',
        'ControllerNode',
        ['-p', 'controller_type:=pp'],
        _controller_check,
    ),
    'controller_pid': (
        'controller_node',
        'ControllerNode',
        ['-p', 'controller_type:=pid'],
        _controller_check,
    ),
    'estimator': ('estimator_node', 'EstimatorNode', [], _estimator_check),
    'supervisor': ('supervisor_node', 'SupervisorNode', [], _no_check),
    'scenario': ('scenario_node', 'ScenarioNode', [], _no_check),
    'relay': ('relay_node', 'RelayNode', [], _no_check),
    'recorder': ('recorder_node', 'RecorderNode', ['-p', 'bag_path:=BAG'], _no_check),
    'sampler': ('sampler_node', 'SamplerNode', [], _sampler_check),
    'outside_sim': ('outside_sim_node', 'OutsideSimNode', [], _outside_sim_check),
}


@pytest.fixture
def ros(ros_domain_id: int) -> Iterator[int]:
    yield ros_domain_id
    try_shutdown()


def _build(key: str, domain: int, tmp_path: Path) -> tuple[Node, Callable[[Any], None]]:
    import importlib

    module, cls, args, check = NODES[key]
    args = [a.replace('BAG', str(tmp_path / 'bag')) for a in args]
    rclpy.init(args=['--ros-args', *args], domain_id=domain)
    node_cls = getattr(importlib.import_module(f'gpc_ros.nodes.{module}'), cls)
    return node_cls(), check


def _names(node: Node) -> list[str]:
    result = node.list_parameters([], 0)
    return sorted(n for n in result.names if n != 'use_sim_time')


def _writable(node: Node) -> list[str]:
    return [n for n in _names(node) if not node.describe_parameter(n).read_only]


def _valid_value(current: Any) -> st.SearchStrategy[Any]:
    """A value the node should accept: near a numeric start value, else the start value."""
    if isinstance(current, float) and math.isfinite(current):
        lo, hi = sorted((current * 0.9, current * 1.1)) if current else (0.0, 0.0)
        return st.floats(lo, hi)
    return st.just(current)


def _burst_strategy(node: Node) -> st.SearchStrategy[list[tuple[str, Any]]]:
    names = _names(node)
    writable = _writable(node) or names
    # values around the start-up values (not the current ones: Hypothesis replays a strategy
    # and needs it to be the same every time)
    start = {name: node.get_parameter(name).value for name in names}
    values = {name: _value_for(value) for name, value in start.items()}
    pairs = st.one_of(st.sampled_from(writable), st.sampled_from(names)).flatmap(
        lambda name: st.tuples(st.just(name), values[name])
    )
    random_burst = st.lists(pairs, min_size=1, max_size=3, unique_by=lambda p: p[0])
    # About half the examples set one writable parameter to a valid value, so that "the core
    # runs after every accepted set" is checked in every run (random bursts alone were
    # accepted 1-5 times in about 28 sets, and 0 times is likely in a run of 20 examples).
    valid = st.sampled_from(writable).flatmap(
        lambda name: st.tuples(st.just(name), _valid_value(start[name]))
    )
    return st.one_of(st.lists(valid, min_size=1, max_size=1), random_burst)


def _parameter(name: str, value: Any) -> Parameter:
    return Parameter(name, value=value)


@pytest.mark.parametrize('key', list(NODES))
def test_random_parameter_bursts(key: str, ros: int, tmp_path: Path) -> None:
    node, check = _build(key, ros, tmp_path)
    stats = {'sets': 0, 'accepted': 0, 'rejected': 0, 'type': 0}
    strategy = _burst_strategy(node)
    writable = _writable(node)
    start = {name: node.get_parameter(name) for name in _names(node)}  # typed: [] stays a list
    try:

        @settings(
            max_examples=20,
            deadline=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
        )
        @given(data=st.data())
        def bursts(data: st.DataObject) -> None:
            burst = data.draw(strategy)
            params = [_parameter(n, v) for n, v in burst]
            atomic = data.draw(st.booleans())
            if atomic:
                results = [node.set_parameters_atomically(params)]
                named = [[n for n, _ in burst]]
            else:
                results = node.set_parameters(params)
                named = [[n] for n, _ in burst]
            changed = [
                n for r, names in zip(results, named, strict=True) if r.successful for n in names
            ]
            try:
                _check_results(results, named, stats)
                if changed:
                    check(node)
            finally:
                # Back to the start values, so the next example starts where this one did.
                restore = [start[n] for n in changed]
                if restore:
                    restored = node.set_parameters_atomically(restore)
                    assert restored.successful, (changed, restored.reason)

        bursts()
    finally:
        node.destroy_node()
    print(f'\n{key}: {stats}')
    assert stats['rejected'] > 0  # the strategy does reach the validation
    if writable:
        assert stats['accepted'] > 0  # and the check after accepted sets ran
    else:  # every parameter read-only (scenario, recorder): nothing can be accepted
        assert stats['accepted'] == 0


def _check_results(results: Any, named: list[list[str]], stats: dict[str, int]) -> None:
    """Every rejection has a reason naming the parameter (rclpy's type check aside)."""
    for result, names in zip(results, named, strict=True):
        stats['sets'] += 1
        if result.successful:
            stats['accepted'] += 1
            continue
        stats['rejected'] += 1
        assert result.reason, f'{names}: rejected without a reason'
        if result.reason.startswith(RCLPY_TYPE_CHECK):
            # rclpy's own type check (before any node callback) does not name the
            # parameter; its result is the one at the parameter's position
            stats['type'] += 1
            continue
        assert any(n in result.reason for n in names), (names, result.reason)


HUGE_POLYNOMIALS = ['(1-0.5q^-1)^1000000', 'q^-100000', '1, ' * 3000 + '1']


@pytest.mark.parametrize('text', HUGE_POLYNOMIALS, ids=['power', 'delay', 'list'])
def test_huge_polynomial_rejected_before_parsing(text: str, ros: int, tmp_path: Path) -> None:
    """A polynomial parameter with more than MAX_POLY_TERMS coefficients is rejected with a
    reason naming it, before the text is expanded or its roots computed (either would keep the
    node busy for minutes: see the xfail below); the controller goes on with its old P."""
    from gpc_ros.nodes.params import MAX_POLY_TERMS

    node, check = _build('controller_gpc', ros, tmp_path)
    try:
        before = node.get_parameter('P').value
        (result,) = node.set_parameters([Parameter('P', value=text)])
        assert not result.successful
        assert result.reason.startswith('P: at most') and str(MAX_POLY_TERMS) in result.reason
        assert node.get_parameter('P').value == before
        check(node)
    finally:
        node.destroy_node()


PARSE_CPU_LIMIT_S = 10
"""CPU seconds for the child below: the imports take about 1 s of CPU, expanding the power
(convolutions of a million terms) hours. CPU time, not wall time: a loaded machine (the
suite's lanes at nice 19) took more than 5 s of wall time for the imports alone."""


def test_parse_poly_bounds_a_huge_power() -> None:
    import signal
    import subprocess
    import sys

    from gpc_ros.core.poly import MAX_PARSED_DEGREE

    limits = (PARSE_CPU_LIMIT_S, PARSE_CPU_LIMIT_S + 5)
    code = (
        f'import resource; resource.setrlimit(resource.RLIMIT_CPU, {limits})\n'
        "from gpc_ros.core.poly import parse_poly; parse_poly('(1-0.5q^-1)^1000000', name='P')"
    )
    done = subprocess.run(
        [sys.executable, '-c', code], check=False, capture_output=True, text=True
    )
    if done.returncode in {-signal.SIGXCPU, -signal.SIGKILL}:  # the soft limit, the hard one
        pytest.fail(f'parse_poly still busy after {PARSE_CPU_LIMIT_S} s of CPU')
    assert done.returncode == 1
    assert done.stderr.splitlines()[-1] == (
        "ValueError: P: cannot parse '(1-0.5q^-1)^1000000' as a polynomial in q^-1: "
        f'degree above {MAX_PARSED_DEGREE} (power 1000000)'
    )


def test_pid_gain_that_overflows_the_law_is_rejected(ros: int, tmp_path: Path) -> None:
    """K_c = 1e308 with a derivative term gives a law with non-finite coefficients: the set is
    rejected naming K_c (found by the bursts above: the retune used to raise inside the
    post-set callback, i.e. in the parameter service, and take the node down; PIDConfig now
    rejects it, and the node still tries every retune on a copy first)."""
    node, check = _build('controller_pid', ros, tmp_path)
    try:
        (derivative,) = node.set_parameters([Parameter('tau_d_s', value=2.0)])
        assert derivative.successful, derivative.reason
        (result,) = node.set_parameters([Parameter('K_c', value=1e308)])
        assert not result.successful
        assert result.reason.startswith('K_c: ') and 'non-finite coefficients' in result.reason
        assert node.get_parameter('K_c').value != 1e308
        check(node)
    finally:
        node.destroy_node()


def test_pid_config_rejects_a_gain_that_overflows() -> None:
    from gpc_ros.control.pid import PIDConfig

    with pytest.raises(ValueError, match='K_c'):
        PIDConfig(K_c=1e308, tau_i_s=10.0, tau_d_s=2.0)
