"""
The rig-side identification (``identification``, ``identified_controller``): the fits, refusals.

The runs are ``simulate()`` of ``config/scenarios/identify.yaml`` on plants whose true values
are known (``PlantParams``); truths are computed independently of the fits (the plant's
documented spool and valve laws, its steady speeds, its environment stiffness: the study
``study.identify``).
"""

from dataclasses import replace
import math
from pathlib import Path

from hydro_force_control import analysis
from hydro_force_control.identification import (IdentificationError, identify, RunData,
                                                sequence_lag)
from hydro_force_control.identified_controller import (controller_values, params_file_text,
                                                       PHASE_MARGIN_DEG)
from hydro_force_control.sim.plant import PlantParams
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.sim.simulation import simulate
from hydro_force_control.study.identify import flow_errors, true_deadtime
from hydro_force_control.target import TargetProfile
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = Scenario.from_yaml(ROOT / 'config' / 'scenarios' / 'identify.yaml')


def run_of(plant=None, software=None, **changes):
    s = replace(SCENARIO, **changes)
    if plant is not None:
        s = replace(s, plant=plant)
    if software is not None:
        s = replace(s, deadtime=software)
    return RunData.from_trace(simulate(s), s), s


@pytest.fixture(scope='module')
def paper_lab():
    data, s = run_of()
    return data, s, identify(data)


# ---------------------------------------------------------------- the fits
def test_paper_lab_deadtime_stiffness_and_flow_are_recovered(paper_lab):
    data, s, ident = paper_lab
    amplitudes = sorted({abs(p.u) for p in ident.pulses if p.used and p.kind == 'pulse'})
    td = true_deadtime(s.plant, s.deadtime, amplitudes)
    assert ident.deadtime.value == pytest.approx(td, rel=0.10)
    assert ident.stiffness.value == pytest.approx(s.plant.environment_stiffness, rel=0.05)
    assert ident.contact_position.value == pytest.approx(s.plant.contact_position, abs=5e-5)
    errors = flow_errors(ident.actuator, s.plant)
    assert max(abs(e) for e in errors.values()) < 0.15, errors
    # paper_lab's valve passes 0.3 of the data sheet at tiny openings: a shape is needed.
    assert ident.flow.shaped and ident.actuator.flow_gain < 0.6
    # The data sheet (the run's model) is 2-3x too fast there, the identified one is not.
    sheet = flow_errors(s.actuator, s.plant)
    assert min(abs(e) for e in sheet.values()) > 0.5
    # The relay's software deadtime is the scenario's.
    assert data.software_deadtime == s.deadtime


def test_the_controller_is_tuned_by_the_tune_rule_for_the_identified_values(paper_lab):
    _, s, ident = paper_lab
    c = ident.controller
    assert c.stabilizer_enabled and c.estimated_deadtime == ident.deadtime.value
    assert c.estimated_stiffness == ident.stiffness.value
    rec = analysis.recommend(ident.deadtime.value + 0.5 * c.period, PHASE_MARGIN_DEG,
                             M=c.estimated_mass, B=analysis.PAPER_RIG['B'], M_x=c.proxy_mass,
                             K_r=ident.stiffness.value, W_0=analysis.PAPER_RIG['W_0'])
    assert c.proxy_viscosity == pytest.approx(rec.B_x, rel=1e-9)
    # The mass is not identifiable from this run: the recorded estimate stays.
    assert not ident.mass_identified and c.estimated_mass == s.controller.estimated_mass


def test_an_ideal_valve_needs_no_flow_gain_shape():
    plant = PlantParams.preset('ideal', environment='rubber')
    data, s = run_of(plant)
    ident = identify(data)
    assert not ident.flow.shaped and ident.actuator.flow_gain == 1.0
    assert ident.flow.scale_extend == pytest.approx(1.0, abs=0.05)
    assert ident.flow.scale_retract == pytest.approx(1.0, abs=0.05)


def test_a_valve_smaller_than_its_data_sheet_scales_the_openings():
    base = PlantParams.preset('ideal', environment='rubber')
    a = base.actuator
    small = replace(a, a_ph=0.6 * a.a_ph, a_tr=0.6 * a.a_tr, a_pr=0.8 * a.a_pr,
                    a_th=0.8 * a.a_th)
    data, s = run_of(replace(base, actuator=small))
    ident = identify(data)
    assert ident.flow.scale_extend == pytest.approx(0.6, rel=0.08)
    assert ident.flow.scale_retract == pytest.approx(0.8, rel=0.08)
    assert ident.actuator.a_ph == pytest.approx(small.a_ph, rel=0.08)


def test_the_relay_lag_is_found_in_the_two_command_sequences():
    rng = np.random.default_rng(3)
    commands = rng.uniform(-0.1, 0.1, 500)
    assert sequence_lag(commands, np.concatenate([np.zeros(30), commands])) == 30
    assert sequence_lag(commands, commands) == 0
    assert sequence_lag(commands, rng.uniform(-0.1, 0.1, 500)) is None


# ---------------------------------------------------------------- refusals, one line each
def test_a_closed_loop_recording_is_not_an_identification_run():
    s = replace(SCENARIO, algorithm='paper', algorithm_options=(), duration=4.0,
                target=TargetProfile.steps([0.0, 300.0], [0.0, 0.5]))
    data = RunData.from_trace(simulate(s), s)
    with pytest.raises(IdentificationError, match="no open-loop pulses .* algorithm 'identify'"):
        identify(data)


def test_a_run_cut_before_contact_says_so():
    data, _ = run_of(duration=10.0)
    with pytest.raises(IdentificationError, match='never reaches contact'):
        identify(data)


def test_a_run_cut_during_the_retractions_says_what_is_missing():
    data, _ = run_of(duration=4.0)
    with pytest.raises(IdentificationError, match='0 extending and .* retracting'):
        identify(data)


def test_a_controller_that_never_ran_is_refused():
    data, _ = run_of(duration=2.0, start_time=3.0)
    with pytest.raises(IdentificationError, match='never ran'):
        identify(data)


# ---------------------------------------------------------------- the controller file
def test_controller_values_keep_the_machine_and_drop_the_run(paper_lab):
    from hydro_force_control.bag.replay import replay_config
    _, _, ident = paper_lab
    recorded = {'algorithm': 'identify', 'lockstep': True, 'target_scenario': '/tmp/x.yaml',
                'identify.travel': 0.05, 'smith.window': 0.2, 'joint_name': 'boom',
                'sensor_timeout': 0.2, 'actuator.A_h': 8.04e-4, 'use_sim_time': True}
    values = controller_values(ident, recorded)
    assert values['algorithm'] == 'paper'
    for dropped in ('lockstep', 'target_scenario', 'use_sim_time'):
        assert dropped not in values
    # The run's options are reset to "not set", so the file applies over a recording.
    assert math.isnan(values['identify.travel']) and math.isnan(values['smith.window'])
    assert values['joint_name'] == 'boom' and values['sensor_timeout'] == 0.2
    assert values['actuator.flow_gain'] == ident.actuator.flow_gain
    assert values['estimated_deadtime'] == ident.deadtime.value
    config = replay_config(values)          # loads as the controller node loads it
    assert config.actuator == ident.actuator and config.controller == ident.controller
    import yaml
    text = params_file_text(values)
    assert 'identify.travel: .nan' in text
    assert yaml.safe_load(text)['controller']['ros__parameters']['proxy_viscosity'] == \
        ident.controller.proxy_viscosity
