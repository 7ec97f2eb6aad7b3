"""The command line's entry points: a usage error is one line and exit code 2 from each."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.parametrize('entry', [['-m', 'gpc_ros'], ['-m', 'gpc_ros.cli']])
def test_usage_error_without_traceback(entry: list[str]) -> None:
    done = subprocess.run(
        [sys.executable, *entry, 'analyze', '--plant', 'Z'],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )
    assert done.returncode == 2
    assert 'Traceback' not in done.stderr
    assert done.stderr.strip() == (
        "gpc-ros: error: --plant: unknown process 'Z'; choose one of A, B, C, D, E, F"
    )
