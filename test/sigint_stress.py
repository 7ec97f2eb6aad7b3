"""Stop stress of the node stack: SIGINT to every node, each exit timed, many cycles.

``bash test/run_isolated.sh .venv/bin/python test/sigint_stress.py --cycles 20 --domain 201``
starts the lock-step stack of ``test/data/stirred_tank_2400s.yaml`` (plant, estimator,
controller, supervisor, scenario) as node processes, waits until samples flow (the plant's
journal grows), optionally SIGKILLs one node mid-run (``--kill plant``) and starts it again
(``--restart``: the plant resumes from its journal), then sends SIGINT to every live node and
times each exit. ``--no-shm`` runs every node with ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``. A node
not back within ``--limit`` seconds is dumped (``py-spy dump --native`` and gdb's ``thread
apply all bt``: :func:`gpc_ros.nodes.processes.native_stacks`) and waited for up to
``--final-wait``; ``--dump-at S`` dumps every
node still there S seconds after the SIGINT. Prints one JSON line per cycle (each node's exit
time, code, CPU seconds, and the main thread's states from ``/proc`` sampled every 20 ms from
the SIGINT to the exit: ``R`` runnable, ``S`` sleeping) and a summary line. Not in the suite:
a diagnosis tool (docs/node-stop.md).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import IO, Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from stack_ros import MODULES, write_params  # noqa: E402

from gpc_ros.nodes.processes import native_stacks, node_child_setup  # noqa: E402
from gpc_ros.scenario.handshake import handshake_parameters  # noqa: E402
from gpc_ros.scenario.params_files import load_params_file  # noqa: E402
from gpc_ros.scenario.stack import build_stack  # noqa: E402

DATA = HERE / 'data' / 'stirred_tank_2400s.yaml'
NODES = ('plant', 'estimator', 'controller', 'supervisor', 'scenario')


def node_env(domain: int, log_dir: Path, *, shm: bool) -> dict[str, str]:
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_LOG_DIR'] = str(log_dir)
    env['PYTHONUNBUFFERED'] = '1'
    env.pop('ROS_STATIC_PEERS', None)
    if not shm:
        env['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
    return env


def main_thread_state(pid: int) -> str | None:
    try:
        with open(f'/proc/{pid}/stat', encoding='ascii') as f:
            return f.read().rsplit(')', 1)[1].split()[0]
    except OSError:
        return None


class Cycle:
    """One start / (kill, restart) / SIGINT cycle."""

    def __init__(self, args: argparse.Namespace, index: int, work: Path) -> None:
        self.args = args
        self.index = index
        self.work = work
        self.dir = work / f'c{index}'
        self.dir.mkdir()
        self.journal = self.dir / 'plant.journal'
        params = load_params_file(DATA)
        params['scenario']['duration_s'] = 8.0 * 100_000  # runs until stopped
        params['scenario']['events'] = []
        full = {n: dict(v) for n, v in params.items()}
        for node, values in handshake_parameters(build_stack(params)).items():
            full.setdefault(node, {}).update(values)
        full['plant'].update({'lockstep.timeout_s': 1.0, 'restart.journal': str(self.journal)})
        self.params = write_params(full, self.dir / 'params.yaml')
        self.env = node_env(args.domain, self.dir, shm=args.shm)
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.files: list[IO[bytes]] = []

    def start(self, name: str, node: str) -> None:
        out = (self.dir / f'{name}.out').open('wb')
        self.files.append(out)
        self.procs[name] = subprocess.Popen(
            [sys.executable, '-m', MODULES[node], '--ros-args', '--params-file', str(self.params)],
            env=self.env,
            stdout=out,
            stderr=subprocess.STDOUT,
            preexec_fn=node_child_setup,  # noqa: PLW1509  (this script starts no threads)
        )

    def wait_journal(self, grow_by: int, timeout_s: float) -> int:
        """Wait until the plant's journal has grown by ``grow_by`` bytes; its size then."""
        size = self.journal.stat().st_size if self.journal.exists() else 0
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            now = self.journal.stat().st_size if self.journal.exists() else 0
            if now >= size + grow_by:
                return now
            time.sleep(0.1)
        return size

    def dump(self, pid: int) -> str:
        return native_stacks(pid)

    def run(self) -> dict[str, Any]:
        args = self.args
        for node in NODES:
            self.start(node, node)
        size0 = self.wait_journal(1, 90.0)
        time.sleep(args.run_s)
        growth = self.wait_journal(0, 0.0) - size0
        killed = None if args.kill == 'none' else args.kill
        if killed is not None:
            self.procs[killed].send_signal(signal.SIGKILL)
            self.procs[killed].wait()
            del self.procs[killed]
            time.sleep(args.after_kill_s)
            if args.restart:
                self.start(f'{killed}2', killed)
                self.wait_journal(200, 60.0)
                time.sleep(args.run_s)
        result = self.stop()
        for f in self.files:
            f.close()
        return {'cycle': self.index, 'journal_growth': growth, **result}

    def stop(self) -> dict[str, Any]:
        args = self.args
        live = {n: p for n, p in self.procs.items() if p.poll() is None}
        start = time.monotonic()
        for p in live.values():
            p.send_signal(signal.SIGINT)
        times: dict[str, float] = {}
        codes: dict[str, int] = {}
        cpu: dict[str, float] = {}
        states: dict[str, dict[str, int]] = {n: {} for n in live}
        hung: list[str] = []
        dumped = False
        pending = dict(live)
        while pending:
            elapsed = time.monotonic() - start
            if args.dump_at and not dumped and elapsed > args.dump_at:
                dumped = True
                for n, p in pending.items():
                    text = self.dump(p.pid)
                    (self.work / f'slow_c{self.index}_{n}.txt').write_text(f'at {elapsed}\n{text}')
            if elapsed > args.limit:
                for n, p in pending.items():
                    hung.append(n)
                    (self.work / f'hang_c{self.index}_{n}.txt').write_text(self.dump(p.pid))
                for n, p in pending.items():
                    try:
                        p.wait(timeout=args.final_wait)
                    except subprocess.TimeoutExpired:
                        p.kill()
                        p.wait()
                    times[n] = round(time.monotonic() - start, 3)
                    codes[n] = p.returncode
                break
            for n, p in list(pending.items()):
                state = main_thread_state(p.pid)
                if state is not None:
                    states[n][state] = states[n].get(state, 0) + 1
                pid, status, usage = os.wait4(p.pid, os.WNOHANG)
                if pid:
                    p.returncode = os.waitstatus_to_exitcode(status)
                    times[n] = round(time.monotonic() - start, 3)
                    codes[n] = p.returncode
                    cpu[n] = round(usage.ru_utime + usage.ru_stime, 3)
                    del pending[n]
            time.sleep(0.02)
        return {'times': times, 'codes': codes, 'cpu_s': cpu, 'states': states, 'hung': hung}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--cycles', type=int, default=10)
    parser.add_argument('--kill', default='none', choices=('none', *NODES))
    parser.add_argument('--restart', action='store_true', help='start the killed node again')
    parser.add_argument('--domain', type=int, default=201)
    parser.add_argument('--run-s', type=float, default=1.5, help='traffic before kill/SIGINT')
    parser.add_argument('--after-kill-s', type=float, default=0.3)
    parser.add_argument('--limit', type=float, default=9.0, help='a node not back by then hung')
    parser.add_argument('--final-wait', type=float, default=90.0)
    parser.add_argument('--dump-at', type=float, default=0.0)
    parser.add_argument('--no-shm', dest='shm', action='store_false')
    parser.add_argument('--work', default=None)
    args = parser.parse_args()
    work = Path(args.work or tempfile.mkdtemp(prefix='sigint_stress_'))
    work.mkdir(parents=True, exist_ok=True)
    hang_cycles = bad_cycles = 0
    for i in range(args.cycles):
        result = Cycle(args, i, work).run()
        hang_cycles += bool(result['hung'])
        bad_cycles += any(c != 0 for c in result['codes'].values())
        print(json.dumps(result), flush=True)
    summary = {
        'summary': True,
        'cycles': args.cycles,
        'hang_cycles': hang_cycles,
        'nonzero_exit_cycles': bad_cycles,
        'shm': args.shm,
        'kill': args.kill,
        'restart': args.restart,
        'work': str(work),
    }
    print(json.dumps(summary), flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
