# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""The environment a launched run gets: the stack's node names and run constants,
:class:`LaunchError`, a free ROS domain id leased by a lock file (:func:`lease_domain`),
the node processes' environment (:func:`ros_environment`: domain id, loopback discovery,
log folder) and the Fast DDS discovery profile of a run.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import random
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

NODE_NAMES = ('plant', 'estimator', 'controller', 'supervisor', 'scenario')
"""Nodes of the stack, in start order (the recorder comes first, see :func:`node_commands`)."""

RECORDER = 'recorder'
MONITOR = 'gpc_run_monitor'
"""The monitor node's name; each launcher adds its pid (two machines each run one)."""
DISCOVERY_RANGES = ('OFF', 'LOCALHOST', 'SUBNET', 'SYSTEM_DEFAULT')
"""Values of ``ROS_AUTOMATIC_DISCOVERY_RANGE`` that rcl accepts."""
RUN_SETTLE_S = 0.1
"""``lockstep.settle_s`` of a launched run unless the scenario file sets it."""
OUTSIDE_SETTLE_S = 2.0
"""``lockstep.settle_s`` of a run with an outside plant unless the scenario file sets it. The
stack's start-up holds both cores of a 2-core machine for about 3 s (vmstat: run queue 9-10,
no idle time) and goes on after its nodes are ready; with sample 0 at once, the plant's
``publish`` and the nodes' answers were 150-300 ms late within the next 1.5 s (a faulthandler
dump of the plant: inside ``Publisher.publish``): two samples missed at Ts / 10 = 0.1 s, in 11
of 41 runs of Process A as an outside plant on a quiet machine. With sample 0 2 s later, none in
16 (the plant's stalls, up to 0.66 s, then came inside the wait)."""
DOMAIN_RANGE = (100, 200)
"""``--domain-id free`` picks from this range (inclusive)."""

_LOCK_DIR = Path(tempfile.gettempdir()) / 'gpc_ros_domains'
_PR_SET_PDEATHSIG = 1


class LaunchError(Exception):
    """The stack could not be started or run (a node failed, nothing happened in time)."""


# -- domain ids -----------------------------------------------------------------------------
@dataclass
class DomainLease:
    """A ROS domain id, held through an exclusive ``flock`` on a file under /tmp."""

    domain_id: int
    _file: TextIO | None = None

    def release(self) -> None:
        if self._file is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self._file, fcntl.LOCK_UN)
            self._file.close()
            self._file = None


def _try_lock(domain_id: int) -> DomainLease | None:
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    handle = (_LOCK_DIR / f'{domain_id}.lock').open('a')
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return None
    return DomainLease(domain_id, handle)


def lease_domain(requested: str | int | None, *, partial: bool = False) -> DomainLease:
    """``'free'``: a random id in :data:`DOMAIN_RANGE` no other ``gpc-ros run`` holds; an int
    (or its text) is used as given (0..232), and locked too when it is free.

    ``None`` (no ``--domain-id``): ``ROS_DOMAIN_ID`` when it is set, else ``'free'``; but a
    ``partial`` run (some nodes run elsewhere) must meet them on a domain both sides know, so
    there it is a :class:`ValueError`.
    """
    setting = '--domain-id'
    if requested is None:
        requested = os.environ.get('ROS_DOMAIN_ID', '').strip() or None
        setting = 'ROS_DOMAIN_ID'
        if requested is None and partial:
            msg = (
                '--domain-id: a run with --nodes meets the other nodes on a domain id every '
                'machine uses: give --domain-id N (or set ROS_DOMAIN_ID) on each'
            )
            raise ValueError(msg)
        requested = requested or 'free'
    if str(requested) != 'free':
        try:
            domain = int(requested)
        except ValueError:
            msg = f"{setting}: expected 0..232 or 'free', got {requested!r}"
            raise ValueError(msg) from None
        if not 0 <= domain <= 232:
            msg = f'{setting}: must be in 0..232, got {domain}'
            raise ValueError(msg)
        return _try_lock(domain) or DomainLease(domain)
    candidates = list(range(DOMAIN_RANGE[0], DOMAIN_RANGE[1] + 1))
    random.shuffle(candidates)
    for domain in candidates:
        lease = _try_lock(domain)
        if lease is not None:
            return lease
    msg = f'no free ROS domain id in {DOMAIN_RANGE[0]}..{DOMAIN_RANGE[1]}'
    raise LaunchError(msg)


RT_PRIORITY_ENV = 'GPC_ROS_RT_PRIORITY'
"""Environment variable: node processes run at this real-time priority (``SCHED_RR``, 1-99)
when set (:func:`gpc_ros.nodes.common.real_time_priority`)."""


def node_environment(env: Mapping[str, str], realtime: bool) -> dict[str, str]:
    """``env`` for the node processes of a run: without ``GPC_ROS_RT_PRIORITY`` in lock step.

    A lock-step run goes as fast as the machine allows; at a real-time priority it takes every
    core for as long as it runs (a two-host lock-step run went at 431 samples/s and the test
    beside it got no CPU for 0.8 s). A real-time run is paced by the wall clock and keeps it.
    """
    out = dict(env)
    if not realtime:
        out.pop(RT_PRIORITY_ENV, None)
    return out


def ros_environment(
    domain_id: int, log_dir: Path, base: Mapping[str, str] | None = None
) -> dict[str, str]:
    """The environment of the run: ``base`` (default ``os.environ``) plus the domain id, the
    log dir (unless set) and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the caller set
    a range (an empty value counts as unset: rcl would read it as SUBNET, multicast).
    ``ROS_STATIC_PEERS`` passes through. A range rcl does not know is an error (rcl would only
    warn and fall back to LOCALHOST)."""
    env = dict(os.environ if base is None else base)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    discovery = env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '').strip()
    if not discovery:
        discovery = 'LOCALHOST'
    if discovery not in DISCOVERY_RANGES:
        msg = (
            f'ROS_AUTOMATIC_DISCOVERY_RANGE: expected one of {", ".join(DISCOVERY_RANGES)}, '
            f'got {discovery!r}'
        )
        raise ValueError(msg)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery
    if not env.get('ROS_LOG_DIR'):
        env['ROS_LOG_DIR'] = str(log_dir)
    env['PYTHONUNBUFFERED'] = '1'
    return env


PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
"""Environment variables naming a Fast DDS XML profile: one set by the caller is left alone."""

DISCOVERY_PROFILE = """\
<?xml version="1.0" encoding="UTF-8" ?>
<!-- gpc-ros run: faster participant discovery of the node processes on one host.
     Only the announcement timing; rmw_fastrtps applies ROS_AUTOMATIC_DISCOVERY_RANGE (no
     multicast, 127.0.0.1 as the initial peer for LOCALHOST) on top of this profile. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="gpc_ros_run_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>20</count>
            <period><sec>0</sec><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
"""
"""The Fast DDS profile :func:`discovery_profile` gives a launched run.

Six node processes and the launcher start their DDS participants within about a second of each
other. With Fast DDS's defaults (5 initial announcements 100 ms apart, then one every 3 s) a pair
of participants that misses each other's initial announcements meets only at the next periodic
one: measured, in about half of the runs some pair took 2.9-3.8 s to discover each other, and
the start-up handshake waits for every pair. With 20 initial announcements 50 ms apart and one
every 0.5 s after, no pair took longer than 1.2 s in the same test (15 runs of 7 bare rclpy
processes each). The periodic announcements cost about 14 small loopback datagrams per second
per participant. The lease duration (20 s: when a silent participant counts as gone) stays.
"""


def discovery_profile(env: dict[str, str], work_dir: Path) -> Path | None:
    """Write :data:`DISCOVERY_PROFILE` into ``work_dir`` and name it in ``env``
    (``FASTRTPS_DEFAULT_PROFILES_FILE``); returns its path, or None when it is not used.

    Not used (Fast DDS defaults, or the caller's own settings) when the caller names a profile
    (:data:`PROFILE_VARIABLES`), when ``DEFAULT_FASTRTPS_PROFILES.xml`` in the current directory
    would be loaded instead, when ``RMW_IMPLEMENTATION`` is not Fast DDS, or when the discovery
    range is not ``LOCALHOST`` (on a LAN the defaults stay).
    """
    if any(env.get(name, '').strip() for name in PROFILE_VARIABLES):
        return None
    if (Path.cwd() / 'DEFAULT_FASTRTPS_PROFILES.xml').exists():
        return None
    rmw = env.get('RMW_IMPLEMENTATION', '').strip()
    if rmw not in ('', 'rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp'):
        return None
    if env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') != 'LOCALHOST':
        return None
    path = work_dir / 'fastdds_discovery.xml'
    path.write_text(DISCOVERY_PROFILE)
    env[PROFILE_VARIABLES[0]] = str(path)
    return path


def process_uptime_s() -> float:
    """Seconds since this process was started (``/proc``), to time ``gpc-ros run`` itself."""
    try:
        fields = Path('/proc/self/stat').read_text().rsplit(')', 1)[1].split()
        start_ticks = int(fields[19])  # field 22 of proc(5): starttime in clock ticks
        uptime = float(Path('/proc/uptime').read_text().split()[0])
        return uptime - start_ticks / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return time.monotonic() - _IMPORTED_AT


_IMPORTED_AT = time.monotonic()
