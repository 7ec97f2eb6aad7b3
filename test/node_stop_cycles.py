"""Start/SIGINT cycles of every node executable: each must be back within a limit.

``python test/node_stop_cycles.py --cycles 200`` (``make stop-cycles``) starts each node
executable of ``setup.py`` (plant, estimator, controller, supervisor, scenario, recorder, relay)
``--cycles`` times, sends SIGINT after a random delay drawn over its start-up (the imports,
``rclpy.init``, the node's construction, the first spins: ``--max-delay``), and requires it to
exit within ``--limit`` seconds. A node still there is dumped (``py-spy dump --native`` when
installed: every thread's Python and native stack) and then killed; the run fails.

The driver itself ignores SIGINT (``--parent-ignores-sigint``, on by default), as a suite or
a script started in the background without job control does, and starts every node through
:class:`gpc_ros.nodes.processes.NodeProcess`, the way ``gpc-ros run`` does: a node that
inherited the ignored SIGINT lost a SIGINT sent during its imports and ran on (every node, 5
cycles of 5).

Acceptable ends: exit code 0 (the node stopped), -SIGINT (Python's default handler, before
the interpreter installed its own), or 1 with a ``KeyboardInterrupt`` traceback (a SIGINT during
the imports: Python's own report). Output must never hold an ``error:`` line (the node's
verdict on a failure) or "Failed to publish log message". Prints one JSON line of results.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gpc_ros.nodes.processes import NodeProcess, native_stacks  # noqa: E402

NODES = ('plant', 'estimator', 'controller', 'supervisor', 'scenario', 'recorder', 'relay')
BIN = Path(sys.executable).parent


def node_argv(node: str, work: Path, index: int) -> list[str]:
    """The command line of one cycle's node (the recorder needs a new bag path)."""
    argv = [str(BIN / node)]
    if node == 'recorder':
        argv += ['--ros-args', '-p', f'bag_path:={work / f"bag{index}"}']
    elif node == 'relay':
        argv += ['--ros-args', '-p', "topics:=['u']"]
    return argv


def verdict(code: int, output: str) -> str | None:
    """None if the way the node ended is acceptable, else why not."""
    lines = output.strip().splitlines()
    if 'Failed to publish log message' in output:
        return 'a log line refused: the context was gone before the node logged'
    if any(': error:' in line for line in lines):
        return 'an error line'
    if code in (0, -signal.SIGINT):
        return None
    if code == 1 and any(line.strip() == 'KeyboardInterrupt' for line in lines):
        # Python's report of a SIGINT during the imports (an extension module's init turns it
        # into "ImportError: initialization failed", its direct cause); after run_node has
        # taken the signals over, a SIGINT raises nothing
        return None
    return f'exit code {code}'


def run(  # noqa: PLR0917  (the command line's options)
    nodes: tuple[str, ...],
    cycles: int,
    limit_s: float,
    min_delay_s: float,
    max_delay_s: float,
    seed: int,
) -> dict[str, object]:
    """The cycles, node by node; the results (``failures`` empty when every node was back
    within ``limit_s`` and ended acceptably)."""
    rng = random.Random(seed)
    work = Path(tempfile.mkdtemp(prefix='gpc_ros_stop_cycles_'))
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_LOG_DIR'] = str(work / 'roslog')
    env['PYTHONUNBUFFERED'] = '1'
    failures: list[str] = []
    stop_s: dict[str, list[float]] = {node: [] for node in nodes}
    index = 0
    for node in nodes:
        for cycle in range(cycles):
            index += 1
            process = NodeProcess(f'{node}{cycle}', node_argv(node, work, index), env, work)
            delay = rng.uniform(min_delay_s, max_delay_s)
            time.sleep(delay)
            process.signal(signal.SIGINT)
            sent = time.monotonic()
            try:
                code = process.popen.wait(timeout=limit_s)
            except subprocess.TimeoutExpired:
                stacks = native_stacks(process.pid)
                process.signal(signal.SIGKILL)
                process.popen.wait()
                failures.append(
                    f'{node} cycle {cycle} (SIGINT {delay:.2f} s after the start): not back '
                    f'within {limit_s} s\n{process.tail(40)}\n{stacks}'
                )
                continue
            stop_s[node].append(time.monotonic() - sent)
            why = verdict(code, process.log_path.read_text(errors='replace'))
            if why is not None:
                failures.append(
                    f'{node} cycle {cycle} (SIGINT {delay:.2f} s after the start): {why}\n'
                    f'{process.tail(40)}'
                )
            else:
                process.log_path.unlink()
    shutil.rmtree(work, ignore_errors=True)
    return {
        'cycles': cycles,
        'limit_s': limit_s,
        'max_stop_s': {n: round(max(v), 3) if v else None for n, v in stop_s.items()},
        'failures': failures,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--cycles', type=int, default=200, help='cycles per node (200)')
    parser.add_argument('--nodes', default=','.join(NODES), help='comma-separated executables')
    parser.add_argument('--limit', type=float, default=2.0, help='seconds to be back (2.0)')
    parser.add_argument(
        '--min-delay', type=float, default=0.0, help='SIGINT at least this long after start (0)'
    )
    parser.add_argument(
        '--max-delay', type=float, default=1.5, help='SIGINT up to this long after start (1.5)'
    )
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument(
        '--parent-ignores-sigint',
        action=argparse.BooleanOptionalAction,
        default=True,
        help='ignore SIGINT here, as a background job does (default: on)',
    )
    options = parser.parse_args(argv)
    if options.parent_ignores_sigint:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    nodes = tuple(n for n in options.nodes.split(',') if n)
    unknown = sorted(set(nodes) - set(NODES))
    if unknown:
        parser.error(f'--nodes: not node executables: {", ".join(unknown)}')
    result = run(
        nodes, options.cycles, options.limit, options.min_delay, options.max_delay, options.seed
    )
    print(json.dumps(result))
    for failure in result['failures']:  # type: ignore[attr-defined]
        print(failure, file=sys.stderr)
    return 1 if result['failures'] else 0


if __name__ == '__main__':
    sys.exit(main())
