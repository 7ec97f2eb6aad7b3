"""`gpc-ros identify`: open-loop identification from the command line (thesis 5.3.2)."""

from __future__ import annotations

import json

import pytest

from gpc_ros.cli.main import main


def identify(capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, object]:
    assert main(['identify', *argv, '--json']) == 0
    result: dict[str, object] = json.loads(capsys.readouterr().out)
    return result


def test_band_pass_filter_gives_the_right_gain_sign_on_rohrs_process(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # Table 5.5: with C_e = 1 the first-order model of F has the wrong gain sign; with
    # C_e = (1-0.9q^-1)^2 it is right and close to -.93/.145. The thesis gives neither its PRBS
    # nor its trace; with --trace auto the estimate is within 0.05 in a1 and 20 % in b0.
    wrong = identify(capsys, '--plant', 'F', '--ce', '1')
    right = identify(capsys, '--plant', 'F', '--ce', '(1-0.9q^-1)^2', '--batch')
    assert wrong['B'][0] < 0  # type: ignore[index]
    A, B = right['A'], right['B']
    assert A[1] == pytest.approx(-0.93, abs=0.05)  # type: ignore[index]
    assert B[0] == pytest.approx(0.145, rel=0.2)  # type: ignore[index]
    assert right['static_gain'] > 0  # type: ignore[operator]
    batch = right['batch']
    assert batch['B'][0] > 0  # type: ignore[index]


def test_first_order_plus_delay_model_of_process_c(capsys: pytest.CaptureFixture[str]) -> None:
    # Table 5.7, C_e = (1-0.9q^-1)^2: -.91 / .012, .023, .065 (same tolerance reasoning as
    # above: a1 within 0.05, the dominant b2 within 20 %).
    out = identify(capsys, '--plant', 'C', '--nb', '2', '--ce', '(1-0.9q^-1)^2')
    assert out['A'][1] == pytest.approx(-0.91, abs=0.05)  # type: ignore[index]
    assert out['B'][2] == pytest.approx(0.065, rel=0.2)  # type: ignore[index]


def test_text_output_and_els(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(['identify', '--plant', 'A', '--prbs', '200', '--method', 'els', '--nc', '1']) == 0
    text = capsys.readouterr().out
    assert 'plant A: 200 samples' in text and 'C     =' in text


def test_input_file(tmp_path: pytest.TempPathFactory, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / 'u.txt'  # type: ignore[operator]
    path.write_text('\n'.join((['0'] * 5 + ['1'] * 5) * 20))  # a 10-sample square wave
    out = identify(capsys, '--plant', 'A', '--input', str(path), '--trace', '10')
    # Process A is first order: the exact model 1 - 0.9048q^-1, 0.0952 is recovered.
    assert out['A'][1] == pytest.approx(-0.9048, abs=1e-3)  # type: ignore[index]
    assert out['B'][0] == pytest.approx(0.0952, abs=1e-3)  # type: ignore[index]


@pytest.mark.parametrize(
    ('argv', 'named'),
    [
        (['--plant', 'Z'], '--plant'),
        (['--plant', 'A', '--ce', '(1-0.9q^-1'], '--ce'),
        (['--plant', 'A', '--ce', '1-1.5q^-1'], 'C_e'),
        (['--plant', 'A', '--trace', 'lots'], '--trace'),
        (['--plant', 'A', '--prbs', '1'], '--prbs'),
        (['--plant', 'A', '--seed', '0'], '--seed'),
        (['--plant', 'A', '--input', '/nonexistent/u.txt'], '--input'),
        (['--plant', 'A', '--na', '-1'], 'na'),
    ],
)
def test_bad_input_is_a_clear_error(
    argv: list[str], named: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(['identify', *argv]) == 2
    err = capsys.readouterr().err
    assert named in err and 'Traceback' not in err
