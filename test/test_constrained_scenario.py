"""Constrained GPC in the analysis commands (issue 17, items 4 and 5): the valve scenario
(params/constrained_valve.yaml against its clipped twin), the active-limit counts per segment in
``gpc-ros run``'s table and ``gpc-ros bag report``, and the ``gpc-ros bag compare`` of both."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from gpc_ros.bag.io import read_bag
from gpc_ros.bag.report import report_bag
from gpc_ros.cli import main as cli
from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import build_stack, run_in_process
from gpc_ros.sim.metrics import segment_metrics

PARAMS = Path(__file__).resolve().parents[1] / 'params'
CONSTRAINED = PARAMS / 'constrained_valve.yaml'
CLIPPED = PARAMS / 'constrained_valve_clipped.yaml'
DURATION_S = 1200.0  # both setpoint steps (400 s, 1000 s), 150 samples
STARTUP = 25  # the open-loop start-up's samples (its levels are set, not planned)


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    code = cli.main(list(argv))
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return captured.out


def _run(capsys: pytest.CaptureFixture[str], scenario: Path, bag: Path) -> str:
    return _cli(
        capsys, 'run', str(scenario), '--in-process', '--quiet', '--out', str(bag),
        '--duration', str(DURATION_S),
    )  # fmt: skip


def _expected_counts(scenario: Path) -> tuple[list[tuple[int, int]], int]:
    """Per segment (active samples, fallbacks) of an in-process run, computed here."""
    params = load_params_file(scenario)
    params['scenario']['duration_s'] = DURATION_S
    rec = run_in_process(build_stack(params))
    active = np.array(rec.diagnostics['constraints_active'])
    fallback = np.array(rec.diagnostics['qp_fallback'])
    rows = segment_metrics(rec.y, rec.w, rec.u, rec.sample_time_s)
    counts = [
        (int(np.sum(active[s.start : s.stop] >= 1)), int(np.sum(fallback[s.start : s.stop] == 1)))
        for s in rows
    ]
    return counts, len(rows)


def _table_counts(table: str) -> list[tuple[int, int]]:
    """The ``active`` and ``fallback`` columns of a results table (the last two)."""
    lines = table.splitlines()
    header = next(i for i, line in enumerate(lines) if line.split()[:2] == ['segment', 'kind'])
    assert lines[header].split()[-2:] == ['active', 'fallback']
    rows = []
    for line in lines[header + 2 :]:
        words = line.split()
        if not words or not words[0].isdigit():
            break
        rows.append((int(words[-2]), int(words[-1])))
    return rows


def test_the_two_scenario_files_differ_only_in_the_constraints() -> None:
    constrained, clipped = load_params_file(CONSTRAINED), load_params_file(CLIPPED)
    limits = {k: v for k, v in constrained['controller'].items() if k.startswith('constraints.')}
    assert limits == {
        'constraints.u_min': 0.0,
        'constraints.u_max': 100.0,
        'constraints.du_max': 15.0,
    }
    without = {k: v for k, v in constrained['controller'].items() if k not in limits}
    assert without == clipped['controller']
    assert {k: v for k, v in constrained.items() if k != 'controller'} == {
        k: v for k, v in clipped.items() if k != 'controller'
    }
    assert clipped['controller']['limits.du_max'] == 15.0  # the clip has the same limits
    assert constrained['estimator'] and clipped['controller']['adaptive'] is True


def test_constrained_and_clipped_valve_runs_and_their_comparison(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    qp, clip = tmp_path / 'qp', tmp_path / 'clip'
    qp_table = _run(capsys, CONSTRAINED, qp)
    clip_table = _run(capsys, CLIPPED, clip)
    expected, n_segments = _expected_counts(CONSTRAINED)
    assert n_segments == 3  # the start, the step up, the step down
    # gpc-ros run: the constrained run's table has the counts per segment, the clipped none
    assert _table_counts(qp_table) == expected
    assert sum(active for active, _ in expected[1:]) > 0, 'the limits bind on the steps'
    assert 'active' not in clip_table.splitlines()[0]
    # the constrained law respects u and Δu limits (after the open-loop start-up) ...
    u = read_bag(qp).signal('u')[: int(DURATION_S / 8.0)]
    assert np.all(u[STARTUP:] >= 0.0) and np.all(u[STARTUP:] <= 100.0)
    assert np.max(np.abs(np.diff(u[STARTUP - 1 :]))) <= 15.0 + 1e-9
    # ... and the clipped law is driven to the valve's end (why the scenario exists)
    u_clip = read_bag(clip).signal('u')[: int(DURATION_S / 8.0)]
    assert np.min(u_clip[STARTUP:]) == 0.0 or np.max(u_clip[STARTUP:]) == 100.0
    # gpc-ros bag compare: one table with both bags' IAE and overshoot per step, and a figure
    figure = tmp_path / 'compare.png'
    out = _cli(capsys, 'bag', 'compare', str(qp), str(clip), '--json', '--plot', str(figure))
    rows = json.loads(out)['rows']
    for segment in ('1', '2'):
        for metric in ('IAE', 'overshoot', 'active'):  # 'overshoot (fit)': names its measure
            (row,) = [
                r for r in rows if r['segment'] == segment and r['metric'].startswith(metric)
            ]
            assert len(row['values']) == 2
            if metric != 'active':
                assert all(v is not None and np.isfinite(v) for v in row['values'])
        (active,) = [r for r in rows if r['segment'] == segment and r['metric'] == 'active']
        assert active['values'] == [expected[int(segment)][0], None]
    assert figure.stat().st_size > 10_000
    text = _cli(capsys, 'bag', 'compare', str(qp), str(clip))
    assert f'[1] {qp}' in text and f'[2] {clip}' in text


def test_bag_report_shows_the_counts_per_segment(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    qp, clip = tmp_path / 'qp', tmp_path / 'clip'
    _run(capsys, CONSTRAINED, qp)
    _run(capsys, CLIPPED, clip)
    expected, _ = _expected_counts(CONSTRAINED)
    assert report_bag(qp).constraints == expected
    assert report_bag(clip).constraints is None
    document = json.loads(_cli(capsys, 'bag', 'report', str(qp), '--json'))
    assert [
        (s['constraints_active_samples'], s['qp_fallbacks']) for s in document['segments']
    ] == expected
    assert _table_counts(_cli(capsys, 'bag', 'report', str(qp))) == expected
    markdown = _cli(capsys, 'bag', 'report', str(qp), '--markdown')
    assert '| active | fallback |' in markdown
    assert 'active' not in _cli(capsys, 'bag', 'report', str(clip)).split('estimator:')[0]


def test_node_stack_bag_has_the_counts(ros_domain_id: int, tmp_path: Path) -> None:
    """The node stack's ``controller/diagnostics`` (every label of the layout) gives the same
    counts in ``gpc-ros run``'s table and ``bag report`` as the in-process run."""
    pytest.importorskip('rclpy')
    from ros_helpers import ros_env  # imports rclpy

    bag = tmp_path / 'ros'
    done = subprocess.run(
        [
            sys.executable, '-m', 'gpc_ros', 'run', str(CONSTRAINED), '--single-process',
            '--quiet', '--duration', str(DURATION_S), '--out', str(bag),
            '--domain-id', str(ros_domain_id),
        ],
        env=ros_env(ros_domain_id, tmp_path / 'roslog'),
        capture_output=True, text=True, timeout=180.0, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    expected, _ = _expected_counts(CONSTRAINED)
    diagnostics = read_bag(bag).series('controller/diagnostics')
    assert 'lambda' in diagnostics.labels  # the node's full layout, not the in-process one
    assert _table_counts(done.stdout) == expected
    assert report_bag(bag).constraints == expected
    params = yaml.safe_dump(read_bag(bag).params['/controller'])
    assert 'constraints' in params
