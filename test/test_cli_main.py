"""The command line's entry points: a usage error is one line and exit code 2 from each."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.parametrize('entry', [['-m', 'gpc_ros'], ['-m', 'gpc_ros.cli.main']])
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


def test_run_progress_bar_on_a_terminal_only() -> None:
    # On a terminal the bar ends at the scenario's length; with --quiet (or no terminal) it
    # writes nothing and tqdm is never imported (gpc-ros run starts its nodes without it).
    code = (
        'import io, sys\n'
        'class Terminal(io.StringIO):\n'
        '    def isatty(self): return True\n'
        'from gpc_ros.cli.run import progress_bar\n'
        'for quiet in (True, False):\n'
        '    sys.stderr = Terminal()\n'
        '    with progress_bar(10.0, quiet=quiet) as update:\n'
        '        update(4.0); update(20.0)\n'
        '    text, sys.stderr = sys.stderr.getvalue(), sys.__stderr__\n'
        '    print(quiet, "tqdm" in sys.modules, repr(text))\n'
    )
    done = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, check=True, timeout=60
    )
    quiet, shown = done.stdout.splitlines()
    assert quiet == "True False ''"
    assert shown.startswith('False True') and '10.0/10.0 s' in shown


def test_run_results_of_a_bag_without_samples_is_a_note(tmp_path: Path) -> None:
    # A stack that failed before sample 0 (the plant gave up waiting) leaves connections but no
    # messages; gpc-ros run then reports the node failure (exit 1), not a bad bag (exit 2).
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from gpc_ros.cli.run import results

    store = get_typestore(Stores.ROS2_JAZZY)
    bag = tmp_path / 'bag'
    writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    writer.add_connection('/clock', 'rosgraph_msgs/msg/Clock', typestore=store)
    for topic in ('/y', '/u', '/setpoint'):
        writer.add_connection(topic, 'std_msgs/msg/Float64', typestore=store)
    writer.close()
    table, complete = results(bag, 20)
    assert not complete
    assert table == f'(bag {bag}: no complete sample (y, u and setpoint))'


def test_a_subcommand_imports_only_its_own_module() -> None:
    """``gpc-ros run`` builds only its own parser (the others' modules, and the SciPy of
    ``analyze``, stay unloaded); ``gpc-ros --help`` and a misspelt command see all five."""
    code = (
        'import sys; from gpc_ros.cli.main import build_parser; build_parser("run"); '
        'print(sorted(m for m in sys.modules'
        ' if m.startswith("gpc_ros.cli.") and m != "gpc_ros.cli.main"), '
        '"scipy.optimize" in sys.modules)'
    )
    done = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, check=True, timeout=60
    )
    assert done.stdout.split() == ["['gpc_ros.cli.run']", 'False']
    for args in (['--help'], ['rn']):
        out = subprocess.run(
            [sys.executable, '-m', 'gpc_ros', *args],
            capture_output=True,
            text=True,
            check=False,
            timeout=60,
        )
        assert out.returncode == (0 if args == ['--help'] else 2)
        for command in ('analyze', 'bag', 'identify', 'param', 'run'):
            assert command in out.stdout + out.stderr


def test_param_unknown_name_lists_the_close_names() -> None:
    """``gpc-ros param get /controller n3``: the controller's n1, n2 and nu are named (difflib
    rates a one-character slip in a two-character name 0.5)."""
    from gpc_ros.cli.param import _unknown

    known = ['C_c', 'P', 'controller_type', 'lam', 'n1', 'n2', 'nu', 'use_sim_time']
    assert _unknown('/controller', ['n2', 'n3'], known) == (
        "node /controller has no parameter 'n3'; close names: nu, n2, n1"
    )
    assert _unknown('/controller', ['xyz'], known) == "node /controller has no parameter 'xyz'"
    assert _unknown('/controller', ['n2', 'lam'], known) is None


def test_an_unmet_target_gets_the_supervisors_out_of_reach_decision() -> None:
    """Under an unmet verdict: the last decision on its loop when that said out of reach; not
    when a later decision moved the knob again, nor under a met verdict."""
    from gpc_ros.cli.run import reach_notes

    reach = 'target out of reach: mean S_u² = 0.55 vs target 0.25 with c1 at its upper bound'
    rows = [
        {'t_s': 600.0, 'decision': "75 servo: τ63 = 6.6 s vs target 30 s (fit) {'n2': 9}"},
        {'t_s': 808.0, 'decision': f"101 regulatory: {reach} {{'C_c': '1 - 0.95q^-1'}}"},
        {'t_s': 900.0, 'decision': '112 measurement: measurement rejected: y jump'},
    ]
    verdicts = [
        'τ63 target 30 s: met (the median of the last 3 is 31 s, ±20% allowed)',
        'S_u² target 0.25: not met (the median of the last 3 is 0.55, ±20% allowed)',
    ]
    assert reach_notes(verdicts, rows) == [*verdicts, f'  the supervisor at 808 s: {reach}']
    moved = {'t_s': 950.0, 'decision': "118 regulatory: c1 0.95 -> 0.9 {'C_c': '1 - 0.9q^-1'}"}
    assert reach_notes(verdicts, [*rows, moved]) == verdicts
    met = [verdicts[0], verdicts[1].replace('not met', 'met')]
    assert reach_notes(met, rows) == met
