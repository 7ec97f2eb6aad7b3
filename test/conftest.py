"""Test-wide settings: DDS on loopback, logs in a temporary folder, one domain id per test."""

from __future__ import annotations

import itertools
import os
import tempfile
from collections.abc import Iterator

import pytest
from hypothesis import HealthCheck, settings

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='gpc_ros_roslog_'))

settings.register_profile(
    'gpc_ros', deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile('gpc_ros')

_worker = os.environ.get('PYTEST_XDIST_WORKER', 'gw0')
_WORKER_INDEX = int(_worker[2:]) if _worker.startswith('gw') and _worker[2:].isdigit() else 0
# Domain ids 0..232 are valid; each xdist worker owns a disjoint block of 50 from
# GPC_TEST_DOMAIN_BASE (default 20), so two test runs at once can be given disjoint blocks.
_BASE = int(os.environ.get('GPC_TEST_DOMAIN_BASE', '20'))
_domain_ids = itertools.count(_BASE + 50 * _WORKER_INDEX)


@pytest.fixture
def ros_domain_id() -> Iterator[int]:
    """A ROS_DOMAIN_ID no other test in this run uses, exported for child processes."""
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
