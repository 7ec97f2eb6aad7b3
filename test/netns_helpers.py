"""Test hosts of the tests' own: network namespaces joined by a veth pair (issue 8).

:func:`two_hosts` creates two hosts, ``ip netns add gpct<pid>_<n>_<host>``, joined by one veth
pair with addresses of their own on that link only (``10.213.<n>.1/24`` and ``.2/24``; no default
route, nothing routed anywhere else), ``lo`` up in each. Processes started with
:meth:`TestNetwork.start` run in a host through ``ip netns exec`` and get a parent-death signal;
on exit (every path: the context manager's ``finally``) they are stopped by pid (SIGINT, SIGTERM,
SIGKILL) and the namespaces are deleted, which deletes the veth pair too. Namespaces of a test
process that died without cleaning up (its pid is in the name) are deleted on the next start.

DDS between the hosts (:meth:`TestNetwork.dds_env`): ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
plus ``ROS_STATIC_PEERS`` = the other host's address (unicast discovery over the link only, no
multicast), and a Fast DDS profile with the UDPv4 transport only: namespaces on one machine
share ``/dev/shm`` and the machine id, so Fast DDS would otherwise move the data through shared
memory and the veth link would carry discovery only (measured: data went on through a link that
was down). With UDP only, cutting the link stops the data.

Works inside ``test/run_isolated.sh`` (``unshare -n``: ``ip netns add`` then mounts the new
namespaces under the shared ``/run/netns``) and in the plain environment, as root.
"""

from __future__ import annotations

import contextlib
import ctypes
import itertools
import os
import re
import shutil
import signal
import subprocess
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

PREFIX = 'gpct'
"""Namespace names: ``gpct<pid>_<network>_<host>``."""
SUBNET = '10.213'
"""Link addresses ``10.213.<network>.<host>/24``: inside the test's own namespaces only."""

_networks = itertools.count(1)
_PR_SET_PDEATHSIG = 1

UDP_ONLY_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>gpc_udp_only</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="gpc_udp_only_participant" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>gpc_udp_only</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
"""
"""Fast DDS participant profile: UDPv4 only (no shared memory between the test hosts), with
4 MB socket buffers (``net.core.rmem_max`` here): with the 208 kB default the receiving
sockets overflowed under load (``RcvbufErrors`` in ``/proc/net/snmp``), and a reliable reader
then holds every later message until the writer's next heartbeat repairs the gap (3 s).
``maxInitialPeersRange`` 32: a static peer is tried at participant ids 0..31 (Fast DDS's default
is 4; a host here runs up to six participants per domain)."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    done = subprocess.run(['ip', *args], capture_output=True, text=True, check=False)
    if check and done.returncode != 0:
        msg = f'ip {" ".join(args)}: {done.stderr.strip() or done.returncode}'
        raise RuntimeError(msg)
    return done


def unavailable_reason() -> str | None:
    """Why test hosts cannot be made here (None: they can): not root, no ``ip``, or
    ``ip netns add`` fails."""
    if os.geteuid() != 0:
        return 'test hosts need root (ip netns add); not root here'
    if shutil.which('ip') is None:
        return "test hosts need iproute2's ip command; not found"
    probe = f'{PREFIX}{os.getpid()}_probe'
    done = _ip('netns', 'add', probe, check=False)
    if done.returncode != 0:
        return f'ip netns add failed: {done.stderr.strip() or done.returncode}'
    _ip('netns', 'del', probe, check=False)
    return None


def remove_stale_namespaces() -> list[str]:
    """Delete ``gpct<pid>_*`` namespaces whose test process no longer exists; return them."""
    listing = _ip('netns', 'list', check=False).stdout
    removed = []
    for line in listing.splitlines():
        name = line.split()[0] if line.split() else ''
        match = re.fullmatch(rf'{PREFIX}(\d+)_\w+', name)
        if match is None or Path(f'/proc/{match.group(1)}').exists():
            continue
        _ip('netns', 'del', name, check=False)
        removed.append(name)
    return removed


def _parent_death_signal() -> None:
    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class TestHost:
    """One test host: a network namespace with an address on the link."""

    __test__ = False  # not a pytest test class

    label: str
    netns: str
    interface: str
    address: str
    peer: str = ''
    """The other host's address (its static DDS peer)."""

    def argv(self, command: Sequence[str]) -> list[str]:
        """``command`` run in this host."""
        return ['ip', 'netns', 'exec', self.netns, *command]

    def udp_receive_errors(self) -> int:
        """``RcvbufErrors`` of this host's UDP (``/proc/net/snmp``): datagrams dropped because
        a socket's receive buffer was full."""
        lines = [
            line.split()
            for line in _ip(
                'netns', 'exec', self.netns, 'cat', '/proc/net/snmp'
            ).stdout.splitlines()
            if line.startswith('Udp:')
        ]
        header, values = lines[0], lines[1]
        return int(values[header.index('RcvbufErrors')])

    def link_counters(self) -> tuple[int, int]:
        """Bytes (received, sent) on this host's end of the link."""
        base = ['netns', 'exec', self.netns, 'cat']
        stats = f'/sys/class/net/{self.interface}/statistics'
        rx = int(_ip(*base, f'{stats}/rx_bytes').stdout)
        tx = int(_ip(*base, f'{stats}/tx_bytes').stdout)
        return rx, tx


@dataclass
class HostProcess:
    """A process started in a test host; output in ``log_path``."""

    name: str
    host: TestHost
    popen: subprocess.Popen[bytes]
    log_path: Path

    @property
    def pid(self) -> int:
        return self.popen.pid

    def output(self) -> str:
        text = self.log_path.read_text(errors='replace') if self.log_path.exists() else ''
        return f'--- {self.name} on {self.host.label} (exit {self.popen.poll()}) ---\n{text}'

    def stop(self, grace_s: float = 5.0) -> int:
        """SIGINT, then SIGTERM, then SIGKILL, by pid; the exit code."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.popen.poll() is not None:
                break
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.popen.pid, sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.popen.wait(timeout=grace_s)
        return self.popen.wait()


@dataclass
class TestNetwork:
    """Two test hosts joined by one veth pair, and the processes started in them."""

    __test__ = False

    hosts: list[TestHost]
    work_dir: Path
    processes: list[HostProcess] = field(default_factory=list)

    @property
    def profile(self) -> Path:
        """The UDP-only Fast DDS profile (written on first use)."""
        path = self.work_dir / 'fastdds_udp_only.xml'
        if not path.exists():
            path.write_text(UDP_ONLY_PROFILE)
        return path

    def dds_env(
        self, host: TestHost, domain_id: int, base: Mapping[str, str] | None = None
    ) -> dict[str, str]:
        """The environment of a ROS process in ``host``: ``domain_id``, discovery of the other
        host by static peer over the link (no multicast), UDP only, logs in the work folder."""
        env = {
            k: v
            for k, v in (os.environ if base is None else base).items()
            if not k.startswith(('ROS_', 'FASTDDS_', 'FASTRTPS_'))
        }
        env['ROS_DOMAIN_ID'] = str(domain_id)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env['ROS_STATIC_PEERS'] = host.peer
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(self.profile)
        log_dir = self.work_dir / 'roslog' / host.label
        log_dir.mkdir(parents=True, exist_ok=True)
        env['ROS_LOG_DIR'] = str(log_dir)
        env['PYTHONUNBUFFERED'] = '1'
        return env

    def start(
        self, name: str, host: TestHost, command: Sequence[str], env: Mapping[str, str]
    ) -> HostProcess:
        """Start ``command`` in ``host`` (``ip netns exec`` execs it: the pid is the command's)."""
        log_path = self.work_dir / f'{name}.log'
        with log_path.open('wb') as log:
            popen = subprocess.Popen(
                host.argv(command),
                env=dict(env),
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                preexec_fn=_parent_death_signal,  # noqa: PLW1509  (the test spawns no threads)
            )
        process = HostProcess(name, host, popen, log_path)
        self.processes.append(process)
        return process

    def set_link(self, *, up: bool) -> None:
        """Take the link down (both ends lose carrier) or bring it back."""
        state = 'up' if up else 'down'
        for host in self.hosts:
            _ip('-n', host.netns, 'link', 'set', 'dev', host.interface, state)

    @contextlib.contextmanager
    def link_cut(self) -> Iterator[None]:
        """The link down for the body of the ``with``; up again on every exit."""
        self.set_link(up=False)
        try:
            yield
        finally:
            self.set_link(up=True)

    def outputs(self) -> str:
        return '\n'.join(p.output() for p in self.processes)

    def close(self) -> None:
        for process in reversed(self.processes):
            with contextlib.suppress(Exception):
                process.stop()
        for host in self.hosts:
            _ip('netns', 'del', host.netns, check=False)


@contextlib.contextmanager
def two_hosts(work_dir: Path | None = None) -> Iterator[TestNetwork]:
    """Two test hosts ``h1`` (10.213.n.1) and ``h2`` (10.213.n.2) joined by a veth pair.

    Raises RuntimeError when a namespace or the link cannot be made (call
    :func:`unavailable_reason` first to skip instead). Everything made is removed on exit.
    """
    remove_stale_namespaces()
    n = next(_networks)
    pid = os.getpid()
    folder = work_dir or Path(tempfile.mkdtemp(prefix='gpc_ros_netns_'))
    folder.mkdir(parents=True, exist_ok=True)
    hosts = [
        TestHost(label, f'{PREFIX}{pid}_{n}_{label}', f'gpc{label}', f'{SUBNET}.{n}.{i}')
        for i, label in ((1, 'h1'), (2, 'h2'))
    ]
    hosts[0].peer, hosts[1].peer = hosts[1].address, hosts[0].address
    network = TestNetwork(hosts, folder)
    try:
        for host in hosts:
            _ip('netns', 'add', host.netns)
            # IPv4 addresses of ours only: no IPv6 link-local addresses on the link.
            for scope in ('all', 'default'):
                _ip(
                    'netns',
                    'exec',
                    host.netns,
                    'sysctl',
                    '-q',
                    '-w',
                    f'net.ipv6.conf.{scope}.disable_ipv6=1',
                )
        # The pair is made inside h1 with its peer end in h2: the caller's namespace never
        # holds it.
        first, second = hosts
        _ip(
            '-n', first.netns, 'link', 'add', first.interface, 'type', 'veth',
            'peer', 'name', second.interface, 'netns', second.netns,
        )  # fmt: skip
        for host in hosts:
            _ip('-n', host.netns, 'addr', 'add', f'{host.address}/24', 'dev', host.interface)
            _ip('-n', host.netns, 'link', 'set', 'dev', 'lo', 'up')
            _ip('-n', host.netns, 'link', 'set', 'dev', host.interface, 'up')
        yield network
    finally:
        network.close()
