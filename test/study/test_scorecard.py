"""
The scorecard's readings on synthetic runs whose answers are known, its summary and documents.

The study's summary of those runs; the scorecard's block, its known differences and the verdicts
of the prose, checked against the committed ``docs/results/experiments*.json`` (fast; whether
those are what the experiments give now is ``make docs-check``).
"""

from dataclasses import replace
import json
import math
from pathlib import Path
import re

from hydro_force_control.sim.simulation import Trace, TRACE_FIELDS
from hydro_force_control.study import markers, results
from hydro_force_control.study.experiments import (collect, DOC_BLOCKS, EXPERIMENT_IDS,
                                                   load_experiments, run_experiment, RunResult)
from hydro_force_control.study.experiments import summary as study_summary
from hydro_force_control.study.metrics import evaluate
from hydro_force_control.study.scorecard import (at_least, at_most, claim_ids, CLAIMS, no_relief,
                                                 reading, score, scorecard_table, summary,
                                                 write_scorecard, zero_count)
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def perfect_run(label, scenario):
    """Return a run whose force is the target at every sample (an E0 rod moves from 25 ms)."""
    T = scenario.controller.period
    t = np.arange(scenario.steps) * T
    arrays = {name: np.zeros(len(t)) for name in TRACE_FIELDS}
    p0 = scenario.plant.contact_position
    arrays.update(t=t, in_contact=np.ones(len(t), bool), at_relief=np.zeros(len(t), bool),
                  active=t >= scenario.start_time - 1e-9, limited=np.zeros(len(t), np.int8))
    if scenario.command is not None:
        u = np.array([scenario.command(x) for x in t])
        moving = np.zeros(len(t))
        for k in np.nonzero((u[1:] != u[:-1]) & (u[1:] != 0.0))[0] + 1:
            moving += np.where(t >= t[k] + 0.025 - 1e-9, np.sign(u[k]) * (t - t[k] - 0.025), 0.0)
        arrays.update(u_cmd=u, position=p0 + 0.5 * moving)
    else:
        f_d = np.where(arrays['active'], [scenario.target(x) for x in t], 0.0)
        k_r = scenario.plant.environment_stiffness
        arrays.update(f_d=f_d, f=f_d.copy(), position=p0 + f_d / k_r)
    trace = Trace(**arrays)
    return RunResult(label, scenario, trace, evaluate(trace, scenario), 0.0)


def perfect_runs():
    """Return ``[(Experiment, [perfect RunResult, ...]), ...]`` of E0-E5."""
    return [(e, [perfect_run(label, s) for label, s in e.runs]) for e in load_experiments()]


@pytest.fixture(scope='module')
def perfect():
    return {r.claim.id: r for r in score({e.id: ran for e, ran in perfect_runs()})}


def test_claims_have_unique_ids_and_name_known_experiments():
    ids = claim_ids()
    assert len(ids) == len(set(ids)) == len(CLAIMS) >= 30
    for c in CLAIMS:
        assert re.fullmatch(r'E[0-5]\([a-z]\)', c.id), c.id
        assert c.id[:2] in c.experiments and set(c.experiments) <= set(EXPERIMENT_IDS)
        assert c.paper and c.reading


def test_every_claim_reads_the_runs_of_the_experiment_files(perfect):
    # Every check found its labels and plateaus: one reading per claim, with a measured text.
    assert list(perfect) == list(claim_ids())
    for r in perfect.values():
        assert r.reading.measured and math.isfinite(r.reading.margin)
        assert -1.0 <= r.reading.margin <= 1.0
        assert r.holds == (r.reading.margin > 0.0)


def test_a_plant_that_tracks_perfectly_is_not_what_the_paper_reports(perfect):
    # Perfect tracking meets the stability and accuracy claims and none of the claims about
    # oscillation, delay, lag or steady error: each reading can fail as well as hold.
    holds = {i for i, r in perfect.items() if r.holds}
    assert {'E0(a)', 'E0(b)', 'E1(a)', 'E1(b)', 'E1(d)', 'E1(e)', 'E2(b)', 'E2(c)', 'E3(b)',
            'E3(c)', 'E3(e)', 'E3(g)', 'E3(i)', 'E5(a)', 'E5(d)'} <= holds
    fails = set(perfect) - holds
    assert {'E1(c)', 'E2(a)', 'E2(d)', 'E2(e)', 'E3(a)', 'E3(d)', 'E3(f)', 'E3(h)', 'E3(j)',
            'E4(a)', 'E4(b)', 'E4(c)', 'E4(d)', 'E4(e)', 'E4(f)', 'E5(b)', 'E5(c)'} <= fails
    assert perfect['E1(c)'].reading.measured.startswith('rubber 0.00, 0.00, 0.00 s')
    assert perfect['E1(d)'].reading.measured == '1.00 mm'
    assert perfect['E1(e)'].reading.measured == '0.50 mm'
    assert perfect['E0(a)'].reading.measured == '30 ms'
    assert perfect['E3(a)'].reading.measured == '0 contact losses'


def test_margins_are_signed_distances_in_units_of_the_scale():
    assert at_most(8.0, 10.0, 4.0) == pytest.approx(0.5)
    assert at_least(8.0, 10.0, 4.0) == pytest.approx(-0.5)
    assert at_most(100.0, 10.0, 4.0) == -1.0 and at_least(100.0, 10.0, 4.0) == 1.0
    assert at_most(math.nan, 10.0, 4.0) == -1.0 and at_least(math.nan, 10.0, 4.0) == -1.0
    assert zero_count(0) == 0.5 and zero_count(1) == -0.5 and zero_count(5) == -1.0
    assert no_relief(0.0) == 0.5 and no_relief(0.001) < -0.5
    r = reading('x', 0.3, -0.1, 0.8)
    assert not r.holds and r.margin == -0.1
    assert reading('x', 0.3, 0.1).holds
    assert not reading('x', 0.0).holds       # on the threshold is not beyond it


def test_scorecard_file_lists_every_claim(tmp_path, perfect):
    claim_results = list(perfect.values())
    path = write_scorecard(tmp_path, claim_results, preset='ideal')
    text = path.read_text()
    held, total, _ = summary(claim_results)
    assert f'{held} of {total} claims hold' in text and '`ideal`' in text
    for claim_id in claim_ids():
        assert f'| {claim_id} |' in text
    assert scorecard_table(claim_results).count('\n') == total + 1


# ---------------------------------------------------------------- the study's summary
@pytest.fixture(scope='module')
def done():
    ran = perfect_runs()
    # E0 for real (two 1 s open-loop runs, a fraction of a second): the summary of real runs.
    ran[0] = (ran[0][0], run_experiment(ran[0][0]))
    return ran


@pytest.fixture(scope='module')
def values(done):
    return study_summary(collect(done))


def test_the_summary_names_every_value_with_a_unit_and_holds_the_scorecard(values):
    data = results.to_data('experiments', values)        # lower snake keys, JSON values
    assert all(v.what for v in values.values())
    assert {k: e['unit'] for k, e in data['values'].items() if k.endswith('_onset_delay')} \
        == {'e0_u_minus_onset_delay': 's', 'e0_u_plus_onset_delay': 's'}
    rows = values['claims'].value
    assert [r['claim'] for r in rows] == list(claim_ids())
    assert [r['reading'] for r in rows] == [c.reading for c in CLAIMS]
    assert values['claims_held'].value == sum(r['holds'] for r in rows)
    assert values['claims_total'].value == len(CLAIMS)
    assert values['claims_failing'].value == [r['claim'] for r in rows if not r['holds']]
    assert all(r['holds'] == (r['margin'] > 0.0) for r in rows)


def test_the_summary_reads_the_runs(done, values):
    e0 = {r.label: r for r in done[0][1]}
    assert values['e0_u_plus_onset_delay'].value == e0['u=+1'].metrics['onset_delays'][0]
    assert 0.02 <= values['e0_u_minus_onset_delay'].value <= 0.04
    # A perfect force: no loss, every step settles at once, the position follows f_d / K_r.
    assert values['e1_rubber_contact_losses'].value == 0
    assert values['e1_steel_settling_times'].value == [0.0, 0.0, 0.0]
    assert values['e1_rubber_position_swing'].value == pytest.approx(1.0, rel=1e-3)
    assert values['e1_steel_position_swing'].value == pytest.approx(0.5, rel=1e-3)
    assert values['e3_td_0p6_steady_rms'].value == [0.0] * 4
    assert values['e5a_gain_range'].value == pytest.approx([1.0, 1.0], abs=1e-3)
    assert values['e4_td_0p6_est_0p9_tracking_error'].value == pytest.approx(0.0)


def test_a_changed_run_changes_its_values_and_the_claims(done, values):
    # Steel's rod moves twice as far per newton: its swing doubles and claim E1(e) (0.4-0.6 mm)
    # no longer holds; rubber's numbers stay.
    ran = [(e, list(r)) for e, r in done]
    e1 = next(i for i, (e, _) in enumerate(ran) if e.id == 'E1')
    steel = next(i for i, r in enumerate(ran[e1][1]) if r.label == 'steel')
    old = ran[e1][1][steel]
    p0 = old.scenario.plant.contact_position
    trace = replace(old.trace, position=p0 + 2.0 * (old.trace.position - p0))
    ran[e1][1][steel] = RunResult('steel', old.scenario, trace,
                                  evaluate(trace, old.scenario), 0.0)
    changed = study_summary(collect(ran))
    assert changed['e1_steel_position_swing'].value == pytest.approx(1.0, rel=1e-3)
    assert changed['e1_rubber_position_swing'] == values['e1_rubber_position_swing']
    assert changed['claims_held'].value == values['claims_held'].value - 1
    assert 'E1(e)' in changed['claims_failing'].value
    assert 'E1(e)' not in values['claims_failing'].value


def test_the_summary_needs_every_experiment(done):
    with pytest.raises(ValueError, match='needs every one of E0, E1, E2, E3, E4, E5; ran: E0, E1'):
        study_summary(collect(done[:2]))


def test_the_scorecard_block_is_one_row_per_claim_of_the_scorecard(values):
    study, render = DOC_BLOCKS['scorecard-table']
    assert study == 'experiments'
    data = results.to_data('experiments', values)['values']
    lines = render({k: e['value'] for k, e in data.items()}).splitlines()
    assert len(lines) == 2 + len(CLAIMS)
    for line, claim, row in zip(lines[2:], CLAIMS, values['claims'].value):
        assert line.startswith(f'| {claim.id} | {claim.reading.replace("|", chr(92) + "|")} |')
        assert line.endswith('| yes |' if row['holds'] else '| **no** |')


# ---------------------------------------------------------------- the committed results
def committed(name='experiments'):
    return results.load(name)


def test_the_committed_scorecard_is_of_the_claims_of_the_code():
    # docs/scorecard.md shows the block of the committed claims: they are this code's claims,
    # readings and all (a claim added or reworded needs `make docs`).
    values = committed()
    assert [(r['claim'], r['reading']) for r in values['claims']] \
        == [(c.id, c.reading) for c in CLAIMS]
    assert values['claims_held'] == sum(r['holds'] for r in values['claims'])
    keys = {m.key for m in markers.parse((ROOT / 'docs' / 'scorecard.md').read_text())}
    assert {'scorecard-table', 'experiments.claims_held', 'experiments.claims_total'} <= keys


def test_the_known_differences_list_every_claim_the_committed_scorecard_fails():
    text = (ROOT / 'docs' / 'scorecard.md').read_text()
    start = text.index('## Known differences from the paper')
    listed = re.findall(r'^- \*\*(E\d\([a-z]\))\*\*', text[start:], re.M)
    assert listed == committed()['claims_failing']


def test_the_shipped_report_is_the_committed_study():
    # docs/experiments/ is `experiments all --out docs/experiments`: the same run as
    # docs/results/experiments.json, and its scorecard.md shows the same readings.
    shipped = ROOT / 'docs' / 'experiments'
    stale = ('docs/experiments/ and docs/results/ are of different runs: run '
             '`experiments all --out docs/experiments` and `make docs`')
    assert json.loads((shipped / 'results.json').read_text()) \
        == results.load_data('experiments'), stale
    text = (shipped / 'scorecard.md').read_text()
    for row in committed()['claims']:
        holds = 'yes' if row['holds'] else r'\*\*no\*\*'
        measured = re.escape(row['measured'].replace('|', '\\|'))
        assert re.search(rf'^\| {re.escape(row["claim"])} \|.*\| {measured} \| {holds} \|$',
                         text, re.M), row['claim']


def test_the_verdicts_of_the_prose_on_paper_lab():
    v = committed()
    # README: at 0.6 s no B_x settles (E2).
    assert all(v[f'e2_td_0p6_bx_{bx}_settling_time_max'] is None for bx in ('1e4', '5e4', '1e5'))
    # scorecard.md E3(f): larger swing at 1.2 s, but fewer than 3 band crossings per step.
    assert v['e3_td_1p2_swing'] > max(v['e3_td_0p3_swing'], v['e3_td_0p6_swing'])
    assert v['e3_td_1p2_band_crossings'] < 3.0
    # E4(b): the tracking error grows monotonically with T^_d (T_d = 0.6 s).
    estimates = ('0p3', '0p4', '0p5', '0p6', '0p7', '0p8', '0p9')
    errors = [v[f'e4_td_0p6_est_{e}_tracking_error'] for e in estimates]
    assert errors == sorted(errors) and len(set(errors)) == len(errors)
    # E5(b): the gain falls further above 0.25 Hz, so E5(c) holds.
    assert v['e5b_gain_0p4hz'] < v['e5b_gain_0p2hz'] and 'E5(c)' not in v['claims_failing']
    # The first impact overshoots, more the longer the deadtime (docs/paper-notes.md, 2.).
    first = [v[f'e3_td_{t}_first_overshoot_pct'] for t in ('0p3', '0p6', '1p2')]
    assert 0.0 < first[0] < first[1] < first[2]


def test_the_verdicts_of_the_prose_on_ideal():
    # docs/calibration.md: on `ideal` E1 limit-cycles where paper_lab converges, the first
    # impact at 0.3 s reaches the relief, steel at 0.6 s bounces and E5(b) resonates.
    # (Design note section 4: with B_x = 1e4 and the rig's 0.03 s the model-matched plant's
    # linear loop is past its delay margin, ~0.035 s.)
    ideal, lab = committed('experiments_ideal'), committed()
    for env in ('rubber', 'steel'):
        assert ideal[f'e1_{env}_oscillation_max'] > 100.0, env
        assert lab[f'e1_{env}_oscillation_max'] < 15.0, env
    assert ideal['e1_steel_contact_losses'] >= 3
    assert ideal['e3_td_0p3_relief_fraction'] > 0.0
    assert ideal['e3_td_0p6_steel_contact_losses'] >= 3
    assert ideal['e5b_gain_0p4hz'] > 1.0
