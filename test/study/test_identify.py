"""
The identification goals over random plants (``study.identify``): truths, goals, summary.

The fits themselves are tested in ``test/core/test_identification.py``. Here: the truths the
goals compare with (computed independently of the fits: the plant's documented spool and valve
laws, its steady speeds, its environment stiffness), the goals at the corners of the ranges,
the study's ``summary``, the verdicts docs/identify.md states about the committed
``docs/results/identify.json``, and (``make docs-check``, marker ``docs``) the goals over the
20 plants of that study, run once per session by ``results.run_study('identify')`` and shared
with the check of the committed results (a minute of simulation: not in ``make test``).
"""

import json
import math

from hydro_force_control.sim.plant import PlantParams
from hydro_force_control.study import identify as sid
from hydro_force_control.study import results
from hydro_force_control.tools import identify_goals
import pytest


def test_valve_deadtime_of_a_linear_spool_is_transport_plus_its_mean_delay():
    # g = 1: the opening is the spool position, whose second-order step response lags by
    # 2 zeta / w_n on average (the first moment of its impulse response).
    plant = PlantParams.preset('ideal').replace(transport_delay=0.05)
    w_n = 2.0 * math.pi * plant.spool_natural_frequency
    expected = 0.05 + 2.0 * plant.spool_damping / w_n
    assert sid.valve_deadtime(plant, 0.1) == pytest.approx(expected, rel=2e-3)


# ---------------------------------------------------------------- the goals at the corners
CORNERS = {
    # the shortest deadtime and a stiff block with a nearly ideal valve
    'short deadtime, stiff': {'flow_gain': 0.9, 'transport_delay': 0.01, 'software': 0.0,
                              'environment_stiffness': 2e6, 'coulomb_friction': 20.0,
                              'air_fraction': 0.002},
    # the longest deadtime, weakest valve, softest block, most friction and air
    'long deadtime, soft, weak valve': {'flow_gain': 0.2, 'transport_delay': 0.1,
                                        'software': 0.6, 'environment_stiffness': 1e5,
                                        'coulomb_friction': 100.0, 'air_fraction': 0.02},
}


@pytest.fixture(scope='module')
def corners():
    out = {}
    for name, values in CORNERS.items():
        values = dict(values)
        software = values.pop('software')
        plant = PlantParams.preset('paper_lab').replace(
            stribeck_friction=values['coulomb_friction'], **values)
        out[name] = sid.evaluate_plant(plant, software)
    return out


@pytest.mark.parametrize('corner', CORNERS)
def test_the_goals_hold_at_the_corners_of_the_ranges(corners, corner):
    r = corners[corner]
    print(corner, {k: r[k] for k in ('deadtime', 'deadtime_true', 'deadtime_error',
                                     'stiffness_error', 'flow_error_max', 'steady_rms',
                                     'steady_rms_true', 'contact_losses', 'run_duration')})
    assert abs(r['deadtime_error']) <= sid.GOALS['deadtime_error']
    assert abs(r['stiffness_error']) <= sid.GOALS['stiffness_error']
    assert r['flow_error_max'] <= sid.GOALS['flow_error_max']
    assert r['contact_losses'] == 0 and not r['run_relief'] and not r['run_end_stop']
    assert r['run_duration'] < 60.0
    assert r['steady_ratio'] <= sid.GOALS['steady_ratio']


# ---------------------------------------------------------------- summary (the two corners)
def test_the_summary_of_the_corners_has_units_and_agrees_with_the_runs(corners):
    res = list(corners.values())
    values = sid.summary({'seed': 0, 'results': res})
    data = results.to_data('identify', values)           # keys and values are valid JSON data
    assert all(isinstance(e['unit'], str) for e in data['values'].values())
    v = {k: e['value'] for k, e in data['values'].items()}
    assert v['plants'] == 2 and len(v['plants_table']) == 2
    assert values['deadtime_error_max_pct'].unit == '%'
    assert values['run_contact_force_max'].unit == 'N'
    assert values['worst_stiffness'].unit == 'N/m'
    assert v['deadtime_error_max_pct'] == pytest.approx(
        100 * max(abs(r['deadtime_error']) for r in res), rel=1e-5)
    assert v['run_duration_range'] == pytest.approx(
        sorted(r['run_duration'] for r in res), rel=1e-5)
    ratios = [r['steady_ratio'] for r in res]
    assert v['worst_plant'] == ratios.index(max(ratios))
    assert v['best_plant'] == ratios.index(min(ratios))
    assert v['steady_ratio_within_goal'] == sum(x <= sid.GOALS['steady_ratio'] for x in ratios)
    assert v['contact_losses'] == sum(r['contact_losses'] for r in res)
    assert v['sheet_contact_loss_plants'] == len(v['sheet_contact_loss_plant_ids'])
    # The table rows are the runs' numbers in the table's units.
    for row, r in zip(v['plants_table'], res):
        assert row['air_pct'] == pytest.approx(100 * r['air_fraction'], rel=1e-5)
        assert row['overshoot_sheet_pct'] == pytest.approx(r['overshoot_sheet'], rel=1e-5)
    # The block renders from the JSON values: one row per plant.
    block = sid.goal_block(v)
    assert block.startswith('`--plants 2 --seed 0`: 2 plants:')
    assert len([x for x in block.splitlines() if x.startswith('| ')]) == 1 + 2


def test_the_summary_follows_a_change_of_the_runs(corners):
    res = [dict(r) for r in corners.values()]
    before = sid.summary({'seed': 0, 'results': res})
    res[0]['contact_losses'] += 3
    res[1]['steady_ratio'] = res[0]['steady_ratio'] + 1.0
    res[1]['contact_losses_sheet'] = 5
    after = sid.summary({'seed': 0, 'results': res})
    assert after['contact_losses'].value == before['contact_losses'].value + 3
    assert after['worst_plant'].value == 1 and after['best_plant'].value == 0
    ids = after['sheet_contact_loss_plant_ids'].value
    assert 1 in ids and after['sheet_contact_losses'].value[ids.index(1)] == 5


def test_the_summary_of_no_plant_is_refused():
    with pytest.raises(ValueError, match='no plant'):
        sid.summary({'seed': 0, 'results': []})


def test_the_command_writes_the_report_and_the_results_it_prints(
        corners, monkeypatch, capsys, tmp_path):
    # The command's own wiring, on the corners' runs (no new simulation).
    calls = []

    def fake_run(jobs, plants, seed):
        calls.append((jobs, plants, seed))
        return {'seed': seed, 'results': list(corners.values())}

    monkeypatch.setattr(sid, 'doc_run', fake_run)
    out = tmp_path / 'goals'
    assert identify_goals.main(['--plants', '2', '--seed', '7', '--jobs', '2',
                                '--out', str(out)]) == 0
    assert calls == [(2, 2, 7)]
    printed = capsys.readouterr().out
    data = json.loads((out / 'results.json').read_text())
    assert data['study'] == 'identify' and data['values']['plants']['value'] == 2
    assert data['values']['seed']['value'] == 7
    block = sid.goal_block({k: e['value'] for k, e in data['values'].items()})
    assert printed.strip() == block.strip()
    assert block in (out / 'report.md').read_text()


def test_the_command_refuses_bad_counts_in_one_line(capsys, tmp_path):
    assert identify_goals.main(['--plants', '0', '--out', str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and '--plants must be >= 1' in err
    assert not (tmp_path / 'o').exists()


# ---------------------------------------------------------------- what docs/identify.md states
@pytest.fixture(scope='module')
def committed():
    return results.load('identify')


def test_the_committed_results_support_the_verdicts_of_the_docs(committed):
    v = committed
    n = v['plants']
    rows = v['plants_table']
    assert len(rows) == n
    # "the identification goals ... hold on every plant"
    assert v['deadtime_within_goal'] == v['stiffness_within_goal'] == v['flow_within_goal'] == n
    # "the closed loop with controller.yaml never loses contact"
    assert v['contact_losses'] == 0
    # "settle to the sensor-noise floor (about 2 N)": the plants of the same steady error.
    assert v['same_steady_error_rms_max'] < 2.5
    # "Plant <best> does better identified (its true-value loop has not settled, the
    # identified T_d is longer)"
    best = rows[v['best_plant']]
    assert v['best_steady_ratio'] < 1.0 and best['settling_time_true'] is None
    assert v['best_deadtime_error_pct'] > 0.0
    # "Plant <worst> misses the goal ... neither loop has settled after 10 s; the identified
    # flow at the smallest retracting opening checked is ... % low"
    worst = rows[v['worst_plant']]
    assert v['steady_ratio_max'] > v['goal_steady_ratio']
    assert worst['settling_time'] is None and worst['settling_time_true'] is None
    assert v['worst_retract_flow_low_pct'] > 0.0
    # "where the data-sheet controller overshoots by more than 100 % on ... loses contact on
    # ... and its steady RMS error is ... on the others"
    assert v['sheet_contact_loss_plants'] >= 1 and v['sheet_overshoot_plants'] >= 1


# ---------------------------------------------------------------- the 20 plants (make docs-check)
@pytest.fixture(scope='module')
def random_plants():
    # The study the docs quote, once per session (make docs-check compares it with the JSON).
    return results.run_study('identify')['results']


@pytest.mark.docs
@pytest.mark.parametrize('goal', ['deadtime_error', 'stiffness_error', 'flow_error_max'])
def test_identification_goals_over_20_random_plants(random_plants, goal):
    values = [abs(r[goal]) for r in random_plants]
    assert len(values) == 20
    assert max(values) <= sid.GOALS[goal], (goal, values)


@pytest.mark.docs
def test_the_identified_controller_never_loses_contact_on_20_random_plants(random_plants):
    losses = [r['contact_losses'] for r in random_plants]
    assert sum(losses) == 0, losses


@pytest.mark.docs
@pytest.mark.xfail(strict=True, reason=(
    'measured (seed 0, docs/identify.md): the steady-error ratio is at most 1.2 on 19 of 20 '
    'plants; on the worst (g 0.21, K_r 1.9e6 N/m, T_d 0.68 s, F_c 97 N, 1.9 % air) neither '
    'loop has settled after 10 s and the identified flow at small retracting openings is '
    '6 % low, which slows the unloading after 700 -> 200 N'))
def test_the_steady_error_is_at_most_1p2_times_that_of_the_true_values_on_20_plants(
        random_plants):
    ratios = [r['steady_ratio'] for r in random_plants]
    assert max(ratios) <= sid.GOALS['steady_ratio'], ratios


@pytest.mark.docs
def test_the_identification_run_is_safe_and_short_on_20_random_plants(random_plants):
    assert not any(r['run_relief'] or r['run_end_stop'] for r in random_plants)
    assert max(r['run_duration'] for r in random_plants) < 60.0
