"""``gpc-ros analyze`` end to end: in-process through cli.main and once as the console script."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from gpc_ros.cli import main as cli
from gpc_ros.control.gpc import GPCConfig, design_gpc
from gpc_ros.sim import analysis

TABLE_5_3_LAST_ROW = ['--plant', 'C', '--n2', '10', '--nu', '4', '--p', '(1-0.9q^-1)/0.1']
ROHRS_ROM = ['--plant', 'F', '--model-a', '1-0.93q^-1', '--model-b', '0.145']


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(['analyze', *argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_json_matches_the_analysis_of_table_5_3(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, *TABLE_5_3_LAST_ROW, '--json')
    assert code == 0
    report = json.loads(out)
    A, B, _ = analysis.thesis_process('C')
    design = design_gpc(A, B, GPCConfig(n2=10, nu=4, P=np.array([10.0, -9.0])))
    expected = analysis.closed_loop_poles(design.law, A, B)
    poles = np.array([complex(re, im) for re, im in report['poles']])
    np.testing.assert_allclose(poles, expected, atol=1e-12)
    # thesis row: 0.9004, -0.3545, -0.1824 (4 decimals)
    np.testing.assert_allclose(np.sort(poles[:3].real), [-0.3545, -0.1824, 0.9004], atol=2e-3)
    assert report['stable'] is True
    np.testing.assert_allclose(report['T'], design.law.T, atol=1e-12)
    np.testing.assert_allclose(report['S'], design.law.S, atol=1e-12)
    assert report['lam_start'] == pytest.approx(design.lam_start)
    assert report['n_min'] == 1
    assert report['controller'] == 'gpc'


def test_presets_and_the_model_option(capsys: pytest.CaptureFixture[str]) -> None:
    # Fig 5.21: LW (NU = 2, N1 = 1 for the first-order model), λ = 1, C_c = 1 - .9q^-1.
    code, out, _ = run(
        capsys, *ROHRS_ROM, '--config', 'lw', '--lam', '1', '--cc', '1-.9q^-1', '--json'
    )
    assert code == 0
    report = json.loads(out)
    assert report['max_abs_pole'] == pytest.approx(0.914, abs=1e-3)
    assert report['lam'] == 1.0
    assert report['lam_start'] == pytest.approx(4.54, abs=0.005)


def test_sweep_lists_one_report_per_value(capsys: pytest.CaptureFixture[str]) -> None:
    # Process E under OH: stable only from N2 = 5.
    code, out, _ = run(capsys, '--plant', 'E', '--config', 'oh', '--sweep', 'n2=2:8', '--json')
    assert code == 0
    reports = json.loads(out)
    assert [r['value'] for r in reports] == [2, 3, 4, 5, 6, 7, 8]
    assert [r['stable'] for r in reports] == [False] * 3 + [True] * 4
    assert all(r['parameter'] == 'n2' for r in reports)


def test_continuous_sweep_and_text_output(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, '--plant', 'D', '--config', 'lw', '--sweep', 'lam=280:320:10')
    assert code == 0
    lines = out.strip().splitlines()
    assert len(lines) == 6  # header and 5 values
    assert 'stability changes' in lines[3]  # between λ = 290 and 300 (boundary 298.7)


def test_pole_placement_and_pid(capsys: pytest.CaptureFixture[str]) -> None:
    # Fig 6.5: PP on F with the ROM, p1 = 0.8, C_c = 1 - .9q^-1: max |pole| 0.916 (digest).
    code, out, _ = run(
        capsys, *ROHRS_ROM, '--controller', 'pp', '--p', '1-.8q^-1', '--cc', '1-.9q^-1', '--json'
    )
    assert code == 0
    report = json.loads(out)
    assert {'G', 'H', 'F'} <= report.keys()
    assert report['max_abs_pole'] == pytest.approx(0.916, abs=1e-3)
    code, out, _ = run(
        capsys, '--plant', 'C', '--controller', 'pid', '--kc', '2', '--ti', '5', '--json'
    )
    assert code == 0
    report = json.loads(out)
    assert report['T'] == [1.0]
    np.testing.assert_allclose(report['S'], [2.0 * 1.2, -2.0])
    # PP sweep of p1: the boundary of Fig 6.5 is near 0.905
    code, out, _ = run(
        capsys, *ROHRS_ROM, '--controller', 'pp', '--sweep', 'p1=0.9:0.91:0.01', '--json'
    )
    assert [r['stable'] for r in json.loads(out)] == [False, True]


def _assert_non_blank_png(path: Path) -> None:
    image = imread(path)
    assert image.ndim == 3
    assert float(np.var(image[..., :3])) > 1e-3  # not a blank canvas


def test_plots(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    locus = tmp_path / 'locus.png'
    code, _, _ = run(
        capsys, '--plant', 'D', '--config', 'lw', '--sweep', 'lam=0:600:50', '--plot', str(locus)
    )
    assert code == 0
    _assert_non_blank_png(locus)
    bode = tmp_path / 'bode.png'
    code, _, _ = run(
        capsys, '--plant', 'C', '--config', 'dmf', '--p', '1-.8q^-1', '--plot', str(bode)
    )
    assert code == 0
    _assert_non_blank_png(bode)


@pytest.mark.parametrize(
    ('argv', 'option'),
    [
        (['--plant', 'G'], '--plant'),
        ([], '--plant'),
        (['--plant-a', '1-0.9q'], '--plant'),
        (['--plant-a', '1-0.9q', '--plant-b', '1'], '--plant-a'),
        (['--plant', 'C', '--model-b', 'abc'], '--model-b'),
        (['--plant', 'C', '--model-a', '2-0.9q^-1'], '--model-a'),
        (['--plant', 'C', '--n1', '3', '--n2', '2'], '--n2'),
        (['--plant', 'C', '--nu', '20'], '--nu'),
        (['--plant', 'C', '--lam', '-1'], '--lam'),
        (['--plant', 'C', '--cc', '1-1.5q^-1'], '--cc'),
        (['--plant', 'C', '--config', 'xyz'], '--config'),
        (['--plant', 'C', '--config', 'oh', '--p', '1-.8q^-1'], '--p'),
        (['--plant', 'C', '--controller', 'mpc'], '--controller'),
        (['--plant', 'C', '--sweep', 'n2=5'], '--sweep'),
        (['--plant', 'C', '--sweep', 'zz=1:2'], '--sweep'),
        (['--plant', 'C', '--sweep', 'n2=1.5:3'], '--sweep'),
        (['--plant', 'C', '--controller', 'pid', '--kc', '2'], '--kc'),
        (['--plant', 'C', '--controller', 'pid', '--kc', '2', '--ti', '-1'], '--ti'),
        (['--plant', 'C', '--controller', 'pp', '--p', '1-1.2q^-1'], '--p'),
        (['--plant', 'C', '--controller', 'pp', '--n2', '5'], '--n2'),
        (['--plant', 'C', '--plot', 'out.jpg'], '--plot'),
        (['--plant', 'C', '--fsp', '1-.8q^-1'], '--fsp'),
    ],
)
def test_bad_input_exits_2_naming_the_option(
    capsys: pytest.CaptureFixture[str], argv: list[str], option: str
) -> None:
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert out == ''
    assert option in err
    assert 'Traceback' not in err


def test_argparse_type_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as excinfo:
        cli.main(['analyze', '--plant', 'C', '--n2', 'ten'])
    assert excinfo.value.code == 2
    assert '--n2' in capsys.readouterr().err


def test_console_script(tmp_path: Path) -> None:
    script = Path(sys.executable).with_name('gpc-ros')
    if not script.exists():
        pytest.skip(f'console script not installed next to {sys.executable}')
    env = {**os.environ, 'MPLBACKEND': 'Agg'}
    done = subprocess.run(
        [str(script), 'analyze', *TABLE_5_3_LAST_ROW, '--json'],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
        env=env,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)['stable'] is True
    bad = subprocess.run(
        [str(script), 'analyze', '--plant', 'Z'],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
        env=env,
        cwd=tmp_path,
    )
    assert bad.returncode == 2
    assert '--plant' in bad.stderr
    assert 'Traceback' not in bad.stderr


def test_constraints_are_named_and_the_unconstrained_law_is_analysed(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Issue 17: with limits set the analysis is of the unconstrained law, and says so."""
    code, plain, _ = run(capsys, *TABLE_5_3_LAST_ROW, '--json')
    assert code == 0
    code, limited, _ = run(
        capsys, *TABLE_5_3_LAST_ROW, '--u-max', '100', '--du-max', '4', '--json'
    )
    assert code == 0
    base, report = json.loads(plain), json.loads(limited)
    assert 'note' not in base and 'analysed_law' not in base
    assert report['analysed_law'] == 'unconstrained'
    assert 'u_max = 100, du_max = 4' in report['note']
    for key in ('poles', 'T', 'R', 'S', 'max_abs_pole'):
        assert report[key] == base[key]  # the unconstrained law, unchanged
    code, text, _ = run(capsys, *TABLE_5_3_LAST_ROW, '--y-min', '-1')
    assert code == 0
    first, second = text.splitlines()[:2]
    assert first.startswith('constraints set (y_min = -1)') and 'unconstrained GPC law' in first
    assert second.startswith('plant: Process C')
    code, text, _ = run(capsys, *TABLE_5_3_LAST_ROW)
    assert not text.startswith('constraints')


@pytest.mark.parametrize(
    ('argv', 'message'),
    [
        (['--u-min', '5', '--u-max', '1'], '--u-min: must be below u_max'),
        (['--du-max', '0'], '--du-max: must be positive'),
        (['--controller', 'pp', '--u-max', '1'], '--u-max: not a setting of --controller pp'),
    ],
)
def test_bad_constraint_options_name_the_option(
    capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    code, _, err = run(capsys, '--plant', 'C', *argv)
    assert code == 2
    assert message in err
