"""The outside plant's sample boundary without ROS: the age rule, runs of missed samples, the
external stack and its run plan (what ``gpc-ros run`` starts, remaps and refuses)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from gpc_ros.nodes import run_plan
from gpc_ros.scenario.outside_plant import (
    REMAPS,
    ExternalPlant,
    MissedSamples,
    Reading,
    SamplerConfig,
    not_ready_for_sample_0,
    take_sample,
)
from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import build_stack

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / 'docs' / 'examples' / 'my_process.yaml'


def test_a_sample_takes_the_newest_y_unless_it_is_too_old() -> None:
    y, age = take_sample(None, 10.0, 0.2)
    assert math.isnan(y) and age == math.inf
    y, age = take_sample(Reading(3.0, 9.9), 10.0, 0.2)
    assert y == 3.0 and age == pytest.approx(0.1)
    y, age = take_sample(Reading(3.0, 9.7), 10.0, 0.2)
    assert math.isnan(y) and age == pytest.approx(0.3)
    # exactly at the limit is still fresh
    assert take_sample(Reading(3.0, 9.75), 10.0, 0.25)[0] == 3.0


def test_sample_0_waits_for_a_fresh_y() -> None:
    assert not_ready_for_sample_0(None, 10.0, 0.15) == 'a y from the outside plant'
    # a first y that has gone stale while the rest of the stack came up is not enough
    stale = not_ready_for_sample_0(Reading(3.0, 9.73), 10.0, 0.15)
    assert stale == 'a fresh y from the outside plant (the newest is 0.27 s old)'
    assert not_ready_for_sample_0(Reading(3.0, 9.9), 10.0, 0.15) == ''


def test_a_run_of_missed_samples_is_one_event_at_its_start_and_one_at_its_end() -> None:
    missed = MissedSamples()
    verdicts = [True, False, False, False, True, True, False, True]
    events = [missed.observe(t, fresh, 0.5) for t, fresh in enumerate(verdicts)]
    happened = [(e.ended, e.sample, e.count) for e in events if e is not None]
    assert happened == [(False, 1, 1), (True, 4, 3), (False, 6, 1), (True, 7, 1)]
    assert (missed.total, missed.runs, missed.missing) == (4, 2, False)


def test_the_age_limit_is_one_sample_time_unless_set() -> None:
    assert SamplerConfig(sample_time_s=0.2).age_limit_s == pytest.approx(0.3)
    assert SamplerConfig(sample_time_s=0.2, max_age_s=0.5).age_limit_s == 0.5
    with pytest.raises(ValueError, match=r'max_age_s: must be finite and >= 0, got -1\.0'):
        SamplerConfig(max_age_s=-1.0)
    with pytest.raises(ValueError, match='sample_time_s: must be positive'):
        SamplerConfig(sample_time_s=0.0)


@pytest.mark.parametrize(
    'plant', [None, {'plant': 'external', 'max_age_s': 0.4}], ids=['no_section', 'external']
)
def test_an_outside_plant_stack(plant: dict[str, object] | None) -> None:
    params: dict[str, dict[str, object]] = {'/**': {'sample_time_s': 0.2}, 'controller': {}}
    if plant is not None:
        params['plant'] = plant
    stack = build_stack(params)
    assert isinstance(stack.plant, ExternalPlant)
    assert stack.sample_time_s == 0.2
    for topic in ('sample/y', 'sample/u_applied', 'sample/setpoint', 'y', 'u', 'setpoint'):
        assert topic in stack.topics
    with pytest.raises(ValueError, match="plant: 'external' is an outside plant"):
        stack.plant.reset()


def test_an_unknown_setting_of_an_outside_plant_is_named() -> None:
    params = {'plant': {'plant': 'external', 'max_age': 1.0}, 'controller': {}}
    with pytest.raises(ValueError, match=r"plant: unknown parameters \['max_age'\]"):
        build_stack(params)


def test_the_run_plan_starts_the_sampler_and_remaps_the_readers(tmp_path: Path) -> None:
    stack = build_stack(load_params_file(EXAMPLE))
    plan = run_plan.make_plan(stack, scenario_file=EXAMPLE, bag_path=tmp_path / 'bag')
    assert plan.external and plan.realtime
    assert plan.n_samples == 0  # no duration: until Ctrl-C
    commands = dict(run_plan.node_commands(plan, tmp_path / 'run.yaml'))
    assert commands['plant'][2] == 'gpc_ros.nodes.sampler_node'
    remaps = [arg for rule in REMAPS for arg in ('-r', rule)]
    for name in ('estimator', 'controller'):
        assert commands[name][-len(remaps) :] == remaps
    for name in ('scenario', 'recorder', 'plant'):
        assert '-r' not in commands[name]
    run = plan.run_params(load_params_file(EXAMPLE))
    assert run['plant']['ros__parameters']['lockstep']['max_samples'] == 0
    assert run['plant']['ros__parameters']['lockstep']['mode'] == 'realtime'
    # sample 0 after the stack's start-up load (launch_env.OUTSIDE_SETTLE_S)
    assert run['plant']['ros__parameters']['lockstep']['settle_s'] == 2.0
    scenario = run['scenario']['ros__parameters']
    assert (scenario['setpoint_topic'], scenario['operator_topic']) == (
        'sample/setpoint',
        'setpoint',
    )
    assert run['controller']['ros__parameters']['timing']['mode'] == 'realtime'


@pytest.mark.parametrize('option', ['--in-process', '--single-process'])
def test_gpc_ros_run_refuses_to_simulate_an_outside_plant(tmp_path: Path, option: str) -> None:
    file = tmp_path / 'outside.yaml'
    file.write_text(yaml.safe_dump({'controller': {'ros__parameters': {'sample_time_s': 1.0}}}))
    done = subprocess.run(
        [sys.executable, '-m', 'gpc_ros', 'run', str(file), option, '--out', str(tmp_path / 'b')],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 2
    assert f'{option}: not with an outside plant' in done.stderr
    assert 'Traceback' not in done.stderr


def test_a_real_time_plant_with_a_lock_step_controller_is_refused(tmp_path: Path) -> None:
    scenario = ROOT / 'test' / 'data' / 'process_a_gpc.yaml'
    params = load_params_file(scenario)
    params['plant']['lockstep.mode'] = 'realtime'
    file = tmp_path / 'mixed.yaml'
    doc = {node: {'ros__parameters': values} for node, values in params.items()}
    file.write_text(yaml.safe_dump(doc))
    with pytest.raises(ValueError, match=r"plant lockstep\.mode = 'realtime' with controller "):
        run_plan.make_plan(build_stack(params), scenario_file=file, bag_path=tmp_path / 'b')
    done = subprocess.run(
        [sys.executable, '-m', 'gpc_ros', 'run', str(file), '--out', str(tmp_path / 'b')],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 2
    assert "timing.mode = 'lockstep': both real time or neither" in done.stderr
    # --realtime sets both: accepted
    run_plan.make_plan(
        build_stack(params), scenario_file=file, bag_path=tmp_path / 'b', realtime=True
    )


@pytest.mark.parametrize(
    ('args', 'match'),
    [
        (['--realtime-scale', '0'], '--realtime-scale: must be positive and finite, got 0.0'),
        (['--realtime-scale', 'nan'], '--realtime-scale: must be positive and finite'),
    ],
)
def test_a_bad_realtime_scale_is_named(tmp_path: Path, args: list[str], match: str) -> None:
    scenario = ROOT / 'test' / 'data' / 'process_a_gpc.yaml'
    done = subprocess.run(
        [sys.executable, '-m', 'gpc_ros', 'run', str(scenario), *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 2
    assert match in done.stderr
