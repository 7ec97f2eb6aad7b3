"""Every node executable stops on SIGINT within 2 s, at any moment of its start-up and run.

:mod:`node_stop_cycles` (``make stop-cycles``: 200 cycles of each node) in a short form: 6
cycles of each node, SIGINT at a random moment between 0.1 and 1.5 s after its start (imports,
``rclpy.init``, the node's construction, the first spins), from a parent that ignores SIGINT
(a suite or script in the background). The first 0.1 s are left out: there CPython's own
start-up can swallow the ``KeyboardInterrupt`` before any code of the package runs (seen once;
docs/node-stop.md); ``make stop-cycles`` covers them.

Before the fix every cycle whose SIGINT came during the imports hung (5 of the first 5 cycles,
every node): the node inherited the ignored SIGINT. With 6 cycles per node and the delay
spread over the start-up, a regression of that kind is caught with near certainty; rarer ones
(a ``KeyboardInterrupt`` swallowed by the import machinery: 3 in 1400 cycles) are the business
of the 200-cycle run.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip('rclpy')

from ros_helpers import ros_env

DRIVER = Path(__file__).resolve().parent / 'node_stop_cycles.py'


def test_every_node_is_back_within_2_s_of_sigint(ros_domain_id: int, tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, str(DRIVER), '--cycles', '6', '--min-delay', '0.1', '--max-delay', '1.5'],
        env=ros_env(ros_domain_id, tmp_path),
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    result = json.loads(done.stdout.splitlines()[-1])
    assert result['failures'] == []
    print(f'\nslowest stop per node (s): {result["max_stop_s"]}')
