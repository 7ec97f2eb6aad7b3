"""Test-wide settings: DDS on loopback, logs in a temporary folder, one domain id per test."""

from __future__ import annotations

import itertools
import os
import signal
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from gpc_ros.nodes import launch_env

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

# Every DDS participant of the suite (the test process's observers, the node processes it starts,
# `gpc-ros run` and its nodes) discovers with the announcement timing `gpc-ros run` gives its
# nodes (gpc_ros.nodes.launch_env.DISCOVERY_PROFILE), unless the caller names a profile: the
# tests try the discovery the nodes get. With Fast DDS's defaults (5 announcements 100 ms apart,
# then one every 3 s) a pair that misses the first burst meets only at a periodic announcement;
# measured on the real-time plant-restart test (quiet machine, 3 runs each): 14.2-20.1 s with
# the defaults, 14.5-14.6 s with the profile. Under load, a restarted real-time plant once lost
# the u of 20 samples after it resumed (held, reported; 2026-12-20, series run B): the plant
# checks the matches from its own side only, and the controller's writer matched its new reader
# later; with the defaults "later" can be a 3 s announcement period.
if not any(os.environ.get(name, '').strip() for name in launch_env.PROFILE_VARIABLES):
    launch_env.discovery_profile(os.environ, Path(tempfile.mkdtemp(prefix='gpc_ros_dds_')))  # type: ignore[arg-type]

# A suite started in the background without job control (`make test &` in a script) inherits
# an ignored SIGINT and hands it on to every process it starts: a node SIGINTed by a test
# during its imports never learns of it and runs on, its log empty (reproduced with every node
# executable). With a handler here, children start with SIGINT at its default (exec resets
# handled signals, not ignored ones); gpc_ros.nodes.processes.node_child_setup does the same
# for the nodes of `gpc-ros run`.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='gpc_ros_roslog_'))

# `make test` runs the same examples every time (derandomize): green means green, and a
# failure reproduces. `make explore` (HYPOTHESIS_PROFILE=explore) draws new random examples,
# more of them, to look for what the fixed ones miss; what it finds is a bug to fix, not noise.
settings.register_profile(
    'gpc_ros',
    deadline=None,
    max_examples=60,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    'explore', deadline=None, max_examples=300, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get('HYPOTHESIS_PROFILE', 'gpc_ros'))

_worker = os.environ.get('PYTEST_XDIST_WORKER', 'gw0')
_WORKER_INDEX = int(_worker[2:]) if _worker.startswith('gw') and _worker[2:].isdigit() else 0
# Domain ids 0..232 are valid; each xdist worker owns a disjoint block of 50 from
# GPC_TEST_DOMAIN_BASE (default 20), so two test runs at once can be given disjoint blocks.
_BASE = int(os.environ.get('GPC_TEST_DOMAIN_BASE', '20'))
_domain_ids = itertools.count(_BASE + 50 * _WORKER_INDEX)


def _exported_domain() -> Iterator[int]:
    domain = next(_domain_ids)
    if domain > 232:
        pytest.fail('ran out of ROS domain ids for this worker')
    old = os.environ.get('ROS_DOMAIN_ID')
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    try:
        yield domain
    finally:
        if old is None:
            os.environ.pop('ROS_DOMAIN_ID', None)
        else:
            os.environ['ROS_DOMAIN_ID'] = old


@pytest.fixture
def ros_domain_id() -> Iterator[int]:
    """A ROS_DOMAIN_ID no other test in this run uses, exported for child processes."""
    yield from _exported_domain()


@pytest.fixture(scope='module')
def module_ros_domain_id() -> Iterator[int]:
    """The same for a module-scoped fixture that runs node processes once for its tests."""
    yield from _exported_domain()


# `make unit` runs the suite in three lanes at once (test/lanes.sh), split by what a test needs
# from the machine: `wallclock` (loops on the wall clock, timing asserted: run first in line for
# the CPU), `dds` (other tests with node processes over DDS: lock-step, timing-free) and `cpu`
# (everything in this process). A test with node processes asks for `ros_domain_id` (or a
# module fixture for `module_ros_domain_id`).
WALLCLOCK_FILES = frozenset(
    {
        'test_outside_plant_ros.py',
        'test_ros_realtime.py',
        'test_multihost.py',
        'test_node_stop.py',
    }
)
LANES = ('wallclock', 'dds', 'cpu')


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        '--lane', choices=LANES, default=None, help='run one lane of the suite (test/lanes.sh)'
    )


def lane_of(item: pytest.Item) -> str:
    if item.path.name in WALLCLOCK_FILES:
        return 'wallclock'
    if {'ros_domain_id', 'module_ros_domain_id'} & set(getattr(item, 'fixturenames', ())):
        return 'dds'
    return 'cpu'


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    lane = config.getoption('--lane')
    if lane is None:
        return
    kept = [item for item in items if lane_of(item) == lane]
    dropped = [item for item in items if lane_of(item) != lane]
    if dropped:
        config.hook.pytest_deselected(items=dropped)
    items[:] = kept
