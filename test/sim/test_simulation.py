"""Offline closed loop: scenarios, target profiles, delay exactness, determinism, CSV."""

import math

from hydro_force_control.controller import ControllerParams
from hydro_force_control.sim.plant import PlantParams
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.sim.simulation import simulate, Trace, TRACE_FIELDS
from hydro_force_control.study.experiments import EXPERIMENT_IDS, experiment_path, load_experiment
from hydro_force_control.target import TargetProfile
import numpy as np
import pytest


def short(**kw):
    base = {'duration': 4.0, 'start_time': 0.5,
            'target': TargetProfile.steps([0.0, 300.0], [0.0, 0.5])}
    base.update(kw)
    return Scenario(**base)


# ---------------------------------------------------------------- target profiles
def test_steps_profile_is_piecewise_constant_and_zero_before_the_first_time():
    p = TargetProfile.steps([200.0, 700.0, 200.0], [2.0, 7.0, 12.0])
    assert p(0.0) == 0.0 and p(1.999) == 0.0
    assert p(2.0) == 200.0 and p(6.99) == 200.0 and p(7.0) == 700.0 and p(100.0) == 200.0


@pytest.mark.parametrize('levels, times, match', [
    ([1.0], [0.0, 1.0], 'as many'), ([], [], 'as many'), ([1.0, 2.0], [1.0, 1.0], 'increasing'),
    ([math.nan], [0.0], 'finite')])
def test_steps_profile_rejects_bad_input(levels, times, match):
    with pytest.raises(ValueError, match=match):
        TargetProfile.steps(levels, times)


def test_chirp_matches_the_papers_e5_profile():
    p = TargetProfile.chirp(500.0, 300.0, 8.0, 2.5, 0.1, 5.0)
    assert len(p.cycle_periods) == 56                       # 8.0, 7.9, ..., 2.5 s
    assert p.end - p.start == pytest.approx(294.0)          # paper: 294 s
    assert p(4.9) == 500.0 and p(p.end + 1.0) == 500.0
    assert p(5.0 + 2.0) == pytest.approx(800.0)             # a quarter of the first 8 s cycle
    assert p(5.0 + 8.0 + 7.9 / 4.0) == pytest.approx(800.0)  # a quarter into the second
    t = np.arange(5.0, p.end, 0.001)
    f = np.array([p(x) for x in t])
    assert np.max(np.abs(np.diff(f))) < 1.0                 # continuous phase
    assert f.min() == pytest.approx(200.0, abs=0.1) and f.max() == pytest.approx(800.0, abs=0.1)


def test_chirp_rejects_periods_that_do_not_step_evenly():
    with pytest.raises(ValueError, match='multiple of period_step'):
        TargetProfile.chirp(500.0, 300.0, 8.0, 2.55, 0.1, 0.0)


# ---------------------------------------------------------------- scenarios
def test_scenario_from_yaml_reads_every_section(tmp_path):
    path = tmp_path / 's.yaml'
    path.write_text(
        'name: test\ndeadtime: 0.3\nstart_time: 1\nduration: 5.0\n'
        'controller: {proxy_viscosity: 5.0e4, estimated_deadtime: 0.3}\n'
        'plant: {preset: ideal, environment: steel, mass: 7}\n'
        'actuator: {Q: 4.0e-4}\n'
        'target: {steps: {levels: [100, 400], times: [0, 1]}}\n')
    s = Scenario.from_yaml(path)
    assert s.name == 'test' and s.deadtime == 0.3 and s.start_time == 1
    assert s.controller.proxy_viscosity == 5.0e4
    assert s.plant.environment == 'steel' and s.plant.mass == 7.0
    assert s.actuator.Q == 4.0e-4 and s.plant.actuator.Q == PlantParams().actuator.Q
    assert s.target(1.5) == 400.0


@pytest.mark.parametrize('text, match', [
    ('controller: {proxy_viscosity: -1.0}\n', 'proxy_viscosity'),
    ('controller: {proxy_viscocity: 1.0}\n', 'unknown controller parameters'),
    ('deadtime: 0.015\n', 'not a whole number'),
    ('deadtime: -0.1\n', 'deadtime'),
    ('frobnicate: 1\n', 'unknown scenario keys'),
    ('target: {ramp: {}}\n', "'steps' or 'chirp'"),
    ('plant: {preset: moon}\n', 'moon'),
    ('controller: [1, 2\n', 'malformed YAML at line'),
    ('- 1\n- 2\n', 'expected a mapping')])
def test_bad_scenario_files_give_one_line_errors(tmp_path, text, match):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as info:
        Scenario.from_yaml(path)
    assert '\n' not in str(info.value)


def test_missing_scenario_file_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match='cannot read'):
        Scenario.from_yaml(tmp_path / 'nope.yaml')


@pytest.mark.parametrize('exp_id', EXPERIMENT_IDS)
def test_every_experiment_file_loads(exp_id):
    experiment = load_experiment(experiment_path(exp_id))
    assert experiment.id == exp_id and experiment.runs and experiment.paper
    labels = [label for label, _ in experiment.runs]
    assert len(set(labels)) == len(labels)


def test_experiment_files_use_one_plant_preset_for_all():
    # Issue 3: do not tune the plant per experiment. Only the environment may differ.
    for exp_id in EXPERIMENT_IDS:
        for label, s in load_experiment(experiment_path(exp_id)).runs:
            plant = PlantParams.preset('paper_lab', environment=s.plant.environment)
            assert s.plant == plant, (exp_id, label)


# ---------------------------------------------------------------- the loop
def test_command_is_delayed_by_exactly_the_deadtime_in_samples():
    s = short(deadtime=0.3)
    tr = simulate(s)
    n = 30
    assert np.array_equal(tr.u_applied[n:], tr.u_cmd[:-n])
    assert np.all(tr.u_applied[:n] == 0.0)
    assert np.any(tr.u_cmd != 0.0)


def test_zero_deadtime_applies_the_command_in_the_same_sample():
    tr = simulate(short(deadtime=0.0))
    assert np.array_equal(tr.u_applied, tr.u_cmd)


def test_valve_is_closed_before_start_and_controller_runs_after():
    tr = simulate(short())
    before = tr.t < 0.5 - 1e-9
    assert np.all(tr.u_cmd[before] == 0.0) and not tr.active[before].any()
    assert tr.active[~before].all() and np.any(tr.u_cmd[~before] > 0.0)


def test_same_scenario_gives_the_same_trace_bit_for_bit():
    s = short(plant=PlantParams.preset('paper_lab'), deadtime=0.1)
    a, b = simulate(s), simulate(s)
    for name in TRACE_FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_force_and_velocity_are_computed_from_the_sensors():
    s = short()
    tr = simulate(s)
    p = s.actuator
    assert np.allclose(tr.f, p.A_h * tr.p_h - p.A_r * tr.p_r, rtol=0, atol=1e-9)
    v = np.diff(tr.position) / s.controller.period
    assert np.allclose(tr.v_est[1:], v, rtol=0, atol=1e-12)


def test_open_loop_command_replaces_the_controller():
    s = short(command=TargetProfile.steps([0.0, 0.5], [0.0, 1.0]),
              plant=PlantParams.preset('paper_lab', environment='free'), duration=1.2)
    tr = simulate(s)
    assert np.all(tr.u_cmd[tr.t >= 1.0] == 0.5) and np.all(tr.v_x == 0.0)
    assert tr.position[-1] > tr.position[0] + 1e-3


def test_trace_csv_round_trip(tmp_path):
    tr = simulate(short(duration=1.0))
    path = tmp_path / 't.csv'
    tr.to_csv(path)
    back = Trace.from_csv(path)
    for name in TRACE_FIELDS:
        assert np.array_equal(getattr(back, name), getattr(tr, name)), name
    assert path.read_text().splitlines()[0] == ','.join(TRACE_FIELDS)


def test_stabilizer_state_is_recorded():
    s = short(controller=ControllerParams(stabilizer_enabled=True), deadtime=0.3, duration=6.0)
    tr = simulate(s)
    on = tr.active
    assert np.all(tr.V_D[on] == pytest.approx(300.0 ** 2 / (2 * 5e5)))
    assert np.any(tr.limited[on] != 0)
    assert np.all(tr.v_x[on] <= s.controller.velocity_bound_max)
    assert np.all(tr.v_x[on] >= s.controller.velocity_bound_min)
