"""
The calibration search and the calibration study's named results.

The search: candidates, the resumable log, the report and the command. The study
(``study.calibrate``): the named results of the committed log and sweep and of the reruns, and
the verdicts docs/calibration.md and docs/plant.md state in words, against the committed JSON.
"""

import copy
import json
import math

from hydro_force_control.study import calibrate, calibrate_search, results
from hydro_force_control.study.calibrate_report import read_sweep, tradeoffs
from hydro_force_control.study.calibrate_search import (base_values, candidate_runs, Dimension,
                                                        generation, latin_hypercube, plant_for,
                                                        prune_limit, QUICK, rank_key, read_log,
                                                        SEEDS, Settings, SPACE)
from hydro_force_control.study.scorecard import claim_ids
from hydro_force_control.tools.experiments import main
import numpy as np
import pytest


def records_of(path):
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    return lines[0], lines[1:]


@pytest.fixture(scope='module')
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp('quick')
    assert main(['calibrate', '--quick', '--out', str(out)]) == 0
    return out


def test_quick_search_logs_four_candidates_and_writes_the_report(quick):
    header, records = records_of(quick / 'search.jsonl')
    assert header == QUICK.header()
    assert [(r['generation'], r['index']) for r in records] == [(0, 0), (1, 0), (1, 1), (2, 0)]
    e1 = [c for c in claim_ids() if c[:2] in ('E0', 'E1')]
    for r in records:
        assert r['total'] == len(e1) and r['complete']
        assert set(r['claims']) == set(e1)
        assert r['held'] == sum(v[0] for v in r['claims'].values())
        assert set(r['values']) == {d.name for d in QUICK.space}
    # Generation 0 is the base preset itself.
    assert records[0]['values'] == base_values(QUICK)
    # Generation 2 perturbs the best of the generations before it.
    parent = max(records[:3], key=rank_key)
    child = records[3]['values']
    changed = [n for n in child if child[n] != parent['values'][n]]
    assert 1 <= len(changed) <= len(QUICK.space)
    report = (quick / 'calibration.md').read_text()
    for section in ('## The space', '## The best candidates', 'flow_gain',
                    '4 candidates evaluated', 'The base preset itself holds'):
        assert section in report, section
    # The named results beside the report, consistent with the log.
    data = json.loads((quick / 'results.json').read_text())
    values = {k: e['value'] for k, e in data['values'].items()}
    assert data['study'] == 'calibration'
    assert values['search_candidates'] == len(records) == 4
    assert values['search_complete'] + values['search_stopped_early'] == 4
    assert values['search_claims_total'] == len(e1)
    assert values['search_base_held'] == records[0]['held']
    assert values['search_best_held'] == max(r['held'] for r in records)
    assert data['values']['search_wall_time']['unit'] == 'min'
    # each candidate's time is measured inside its worker: two workers, at most twice the wall
    assert 0.0 < values['search_worker_time'] <= 2 * values['search_wall_time']
    assert values['search_valve_seeds_held'] == [] and values['search_rubber_seed_held'] is None


@pytest.mark.slow
def test_an_interrupted_search_resumes_to_the_same_candidates(tmp_path, quick):
    # A search killed after two candidates leaves its log's first lines (it appends each
    # record as it finishes); two resumed runs, the first stopped by --candidates, evaluate the
    # rest: the same candidates as the uninterrupted search.
    log = tmp_path / 'search.jsonl'
    first = ''.join(line + '\n' for line in
                    (quick / 'search.jsonl').read_text().splitlines()[:3])
    log.write_text(first)
    assert main(['calibrate', '--quick', '--out', str(tmp_path), '--candidates', '3']) == 0
    assert len(log.read_text().splitlines()) == 4
    assert main(['calibrate', '--quick', '--out', str(tmp_path)]) == 0
    text = log.read_text()
    assert text.startswith(first)               # appended, nothing rewritten
    _, resumed = records_of(log)
    _, uninterrupted = records_of(quick / 'search.jsonl')
    strip = [{k: v for k, v in r.items() if k != 'wall_time'} for r in resumed]
    assert strip == [{k: v for k, v in r.items() if k != 'wall_time'} for r in uninterrupted]


def test_a_log_of_another_search_is_refused_in_one_line(tmp_path, capsys):
    log = tmp_path / 'other.jsonl'
    other = dict(QUICK.header(), seed=99)
    log.write_text(json.dumps(other) + '\n')
    assert main(['calibrate', '--quick', '--out', str(tmp_path), '--log', str(log)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'written for a different search' in err
    for bad, message in ((['--jobs', '0'], '--jobs must be >= 1'),
                         (['--minutes', '0'], '--minutes must be > 0'),
                         (['--base', 'garage'], '--base must be one of')):
        assert main(['calibrate', '--quick', '--out', str(tmp_path)] + bad) == 2
        err = capsys.readouterr().err
        assert err.count('\n') == 1 and message in err, bad
    log.write_text('{"kind": "candidate"}\n')
    assert main(['calibrate', '--quick', '--out', str(tmp_path), '--log', str(log)]) == 2
    assert 'not a calibration log' in capsys.readouterr().err


def test_dimensions_map_the_unit_interval_onto_their_range():
    lin = Dimension('x', 2.0, 4.0, False, '')
    log = Dimension('y', 1e-3, 1e-1, True, '')
    assert lin.value(0.5) == 3.0 and lin.coordinate(3.0) == 0.5
    assert log.value(0.5) == pytest.approx(1e-2) and log.coordinate(1e-2) == pytest.approx(0.5)
    assert lin.value(-1.0) == 2.0 and lin.coordinate(10.0) == 1.0       # clipped
    for d in SPACE:
        assert d.lo < d.hi and d.reason
        assert d.value(d.coordinate(d.lo)) == pytest.approx(d.lo)
        assert d.value(d.coordinate(d.hi)) == pytest.approx(d.hi)


def test_latin_hypercube_puts_one_sample_in_each_stratum():
    u = latin_hypercube(8, 3, np.random.default_rng(0))
    assert u.shape == (8, 3)
    for j in range(3):
        assert sorted(np.floor(u[:, j] * 8).astype(int)) == list(range(8))


def test_generations_are_reproducible_and_start_from_the_base_and_the_seeds():
    s = Settings()
    g0 = generation(s, 0, [])
    assert g0[0] == base_values(s) and len(g0) == 1 + len(SEEDS)
    for seed, values in zip(SEEDS, g0[1:]):
        assert {k: values[k] for k, _ in seed} == dict(seed)
    assert generation(s, 1, []) == generation(s, 1, [])
    assert generation(s, 1, []) != generation(Settings(seed=2), 1, [])
    for values in generation(s, 1, []):
        for d in s.space:
            assert d.lo <= values[d.name] <= d.hi


def test_pruning_limit_comes_from_earlier_complete_generations_only():
    s = Settings(slack=1)
    records = [{'generation': 0, 'complete': True, 'failed': 6},
               {'generation': 1, 'complete': True, 'failed': 4},
               {'generation': 1, 'complete': False, 'failed': 2}]
    assert prune_limit(s, 0, records) == math.inf
    assert prune_limit(s, 1, records) == 7
    assert prune_limit(s, 2, records) == 5


def test_candidates_apply_per_environment_values_and_keep_friction_without_a_hump():
    values = {'flow_gain': 0.5, 'coulomb_friction': 120.0,
              'rubber.environment_damping': 1500.0, 'steel.environment_damping': 300.0}
    rubber, steel = plant_for(QUICK, values, 'rubber'), plant_for(QUICK, values, 'steel')
    assert rubber.flow_gain == steel.flow_gain == 0.5
    assert rubber.environment_damping == 1500.0 and steel.environment_damping == 300.0
    assert rubber.stribeck_friction == rubber.coulomb_friction == 120.0


def test_tradeoffs_name_what_the_best_holder_of_a_failed_claim_gives_up():
    def rec(held, margin, claims):
        return {'complete': True, 'held': held, 'margin': margin,
                'claims': {c: [h, 0.0, ''] for c, h in claims.items()}}
    best = rec(2, 1.0, {'E1(a)': True, 'E1(b)': True, 'E1(c)': False})
    other = rec(1, 0.0, {'E1(a)': False, 'E1(b)': False, 'E1(c)': True})
    rows = tradeoffs([best, other])
    assert len(rows) == 1
    claim, share, holder, lost = rows[0]
    assert claim == 'E1(c)' and share == 0.5 and holder is other
    assert lost == ('E1(a)', 'E1(b)')


def test_read_log_returns_no_records_for_a_new_log(tmp_path):
    assert read_log(tmp_path / 'none.jsonl', QUICK) == []
    assert calibrate_search.STAGES[0] == ('E0', 'E1')   # the cheap experiments decide first


@pytest.mark.slow
def test_a_sweep_scores_the_base_along_one_parameter(tmp_path, capsys):
    # The quick stages (E0, E1): the ideal-like flow gain 1 makes E1 ring on steel.
    assert main(['calibrate', '--quick', '--out', str(tmp_path), '--sweep',
                 'flow_gain=0.3,1.0', '--set', 'steel.environment_damping=500']) == 0
    assert capsys.readouterr().err.count('[flow_gain = ') == 2     # progress per value
    text = (tmp_path / 'sweep-flow_gain.md').read_text()
    records = [json.loads(x) for x in
               (tmp_path / 'sweep-flow_gain.jsonl').read_text().splitlines()]
    assert [r['value'] for r in records] == [0.3, 1.0]
    assert records[0]['values']['steel.environment_damping'] == 500.0
    assert records[0]['claims']['E1(b)'][0] and not records[1]['claims']['E1(b)'][0]
    assert '| 1 | ' in text and '| 0.3 | ' in text
    assert 'E1(b)' in text.splitlines()[4]      # a changing claim gets its own column
    data = json.loads((tmp_path / 'sweep-flow_gain-results.json').read_text())
    values = {k: e['value'] for k, e in data['values'].items()}
    assert values['sweep_values'] == [0.3, 1.0] and values['sweep_parameter'] == 'flow_gain'
    assert values['sweep_e1_converges'] == [0.3]        # E1(b) rings at 1
    assert 'E1(b)' in values['sweep_fails'][1] and 'E1(b)' not in values['sweep_fails'][0]
    assert 'sweep_e2c_settling' not in values           # E2 was not run
    for bad, message in ((['--sweep', 'flow_gain'], 'expected NAME=VALUE'),
                         (['--sweep', 'nothing=1'], 'is not a plant field'),
                         (['--sweep', 'environment=1'], 'not a numeric plant field'),
                         (['--sweep', 'flow_gain=a'], 'values must be numbers'),
                         (['--set', 'flow_gain=0.5'], '--set needs --sweep')):
        assert main(['calibrate', '--quick', '--out', str(tmp_path)] + bad) == 2, bad
        err = capsys.readouterr().err
        assert err.count('\n') == 1 and message in err, bad


# ---------------------------------------------------------------- the study's named results
@pytest.fixture(scope='module')
def committed():
    """Return the committed search and sweep, read back (milliseconds)."""
    search = calibrate.read_search()
    sweep = read_sweep(calibrate.CALIBRATION / calibrate.SWEEP_LOG)
    return search, sweep


def _values(summary):
    return {k: v.value for k, v in summary.items()}


def test_search_summary_counts_the_committed_log(committed):
    search, _ = committed
    records = search['records']
    out = calibrate.search_summary(search['settings'], records, search['wall_time'])
    assert all(k.startswith('search_') and isinstance(v, results.Value) for k, v in out.items())
    v = _values(out)
    lines = (calibrate.CALIBRATION / calibrate.SEARCH_LOG).read_text().splitlines()
    assert v['search_candidates'] == len(lines) - 1 == len(records)
    assert v['search_complete'] + v['search_stopped_early'] == v['search_candidates']
    assert out['search_wall_time'].unit == out['search_worker_time'].unit == 'min'
    assert v['search_worker_time'] == pytest.approx(sum(r['wall_time'] for r in records) / 60)
    assert v['search_base_held'] + v['search_base_failed'] == v['search_claims_total']
    assert len(v['search_valve_seeds_held']) == 3        # a uniform gain, two notched spools
    assert out['search_best_pre_sliding_velocity'].unit == 'mm/s'
    assert v['search_best_values']['friction_smoothing_velocity'] * 1e3 == pytest.approx(
        v['search_best_pre_sliding_velocity'])
    # a wall time of another run changes the wall time only
    other = _values(calibrate.search_summary(search['settings'], records, 60.0))
    assert other['search_wall_time'] == 1.0
    assert {k for k in v if v[k] != other[k]} == {'search_wall_time'}


def test_search_summary_follows_its_records(committed):
    search, _ = committed
    records = copy.deepcopy(search['records'])
    base = records[0]
    assert base['generation'] == 0 and base['index'] == 0
    # The base preset made to hold E1(c): it gains a claim over the best candidate.
    base['claims']['E1(c)'][0] = True
    base['held'] += 1
    v = _values(calibrate.search_summary(search['settings'], records, search['wall_time']))
    assert v['search_best_held'] == v['search_base_held'] == 27
    assert 'E1(c)' not in v['search_never_held'] and 'E1(c)' not in v['search_base_fails']


def test_a_report_without_its_wall_time_fails_in_one_line(tmp_path):
    (tmp_path / calibrate.SEARCH_LOG).write_text(
        (calibrate.CALIBRATION / calibrate.SEARCH_LOG).read_text())
    (tmp_path / calibrate.SEARCH_REPORT).write_text('# Plant calibration search\n')
    with pytest.raises(ValueError, match='no "N min of wall time"') as e:
        calibrate.read_search(tmp_path)
    assert '\n' not in str(e.value)
    (tmp_path / calibrate.SEARCH_REPORT).unlink()
    with pytest.raises(ValueError, match='calibration.md: missing'):
        calibrate.read_search(tmp_path)
    with pytest.raises(ValueError, match='sweep-flow_gain.jsonl: missing'):
        read_sweep(tmp_path / calibrate.SWEEP_LOG)
    (tmp_path / 'bad.jsonl').write_text('{"kind": "sweep"}\nnot json\n')
    with pytest.raises(ValueError, match='bad.jsonl:2: not JSON'):
        read_sweep(tmp_path / 'bad.jsonl')


def test_sweep_summary_reads_the_committed_sweep(committed):
    _, sweep = committed
    out = calibrate.sweep_summary(sweep)
    v = _values(out)
    assert v['sweep_values'] == [r['value'] for r in sweep]
    assert v['sweep_held'] == [v['sweep_claims_total'] - len(f) for f in v['sweep_fails']]
    assert out['sweep_e2c_settling'].unit == 's' and out['sweep_e2c_overshoot'].unit == '%'
    n = len(sweep)
    for key in ('sweep_e2c_settling', 'sweep_e5b_gain', 'sweep_e4b_best_estimate',
                'sweep_e1c_rubber_settling'):
        assert len(v[key]) == n, key
    # the first value at which a claim holds is where its column stops failing
    for claim, key in (('E5(b)', 'sweep_e5b_first_holding'),
                       ('E4(b)', 'sweep_e4b_first_holding')):
        first = v[key]
        i = v['sweep_values'].index(first)
        assert claim not in v['sweep_fails'][i]
        assert all(claim in f for f in v['sweep_fails'][:i])
    assert v['sweep_e1c_rubber_settling_slowest'] == max(
        x for times in v['sweep_e1c_rubber_settling'] for x in times if x is not None)


def test_sweep_summary_follows_its_records(committed):
    _, sweep = committed
    records = copy.deepcopy(sweep)
    at = next(r for r in records if r['value'] == 0.4)
    at['claims']['E5(b)'][0] = True                 # E5(b) made to hold at 0.4
    at['held'] += 1
    v = _values(calibrate.sweep_summary(records))
    assert v['sweep_e5b_first_holding'] == 0.4
    at['claims']['E1(c)'][2] = 'rubber 0.9 s; steel 0.1 s'
    v = _values(calibrate.sweep_summary(records))
    assert v['sweep_e1c_rubber_settling_slowest'] == 0.9 and v['sweep_e1c_slowest_value'] == 0.4
    at['claims']['E2(c)'][2] = 'unreadable'
    with pytest.raises(ValueError, match='E2\\(c\\) reads .unreadable.'):
        calibrate.sweep_summary(records)


def test_the_sweep_table_block_shows_the_committed_sweep(committed):
    _, sweep = committed
    values = _values(calibrate.sweep_summary(sweep))
    table = calibrate.DOC_BLOCKS['calibration-sweep-table'][1](values).splitlines()
    assert [c.strip() for c in table[0].strip('|').split('|')[1:]] == [
        f'{g:g}' for g in values['sweep_values']]
    assert len(table) == 2 + 7                  # header, rule, seven rows
    held = table[2].strip('|').split('|')[1:]
    best = values['sweep_held'].index(max(values['sweep_held']))
    assert held[best].strip() == f"**{max(values['sweep_held'])}**"
    assert all('**' not in h for i, h in enumerate(held) if i != best)


def test_the_reruns_name_runs_of_the_experiment_files():
    settings = Settings()
    for plant, experiments in calibrate.RERUNS.items():
        for exp_id, labels in experiments.items():
            runs = candidate_runs(settings, calibrate._PLANTS[plant], exp_id, labels)
            assert [label for label, _ in runs] == list(labels)
            gain = 0.5 if plant == 'flow_gain_0p5' else base_values(settings)['flow_gain']
            assert all(s.plant.flow_gain == gain for _, s in runs)
    assert calibrate.ALTERNATIVE_FLOW_GAIN == 0.5       # the key names say 0p5
    with pytest.raises(ValueError, match="E1 has no run 'tin'"):
        candidate_runs(settings, {}, 'E1', ('rubber', 'tin'))


@pytest.mark.slow
def test_runs_summary_of_the_reruns():
    # The study's own run (one per session: make docs-check reuses it).
    runs = results.run_study('calibration')['runs']
    out = calibrate.runs_summary(runs)
    v = _values(out)
    assert all(out[k].unit == '%' for k in v if k.startswith('opening_'))
    assert 0.0 < v['opening_e3_percentile'] <= v['opening_e3_max'] <= 100.0
    assert 0.0 < v['opening_e2_bx_5e4_max'] <= 100.0 and 0.0 < v['opening_e1_max'] <= 100.0
    assert v['e3_first_overshoot_ratio'] == pytest.approx(
        v['e3_first_overshoot_flow_gain_0p5'] / v['e3_first_overshoot_paper_lab'])
    assert runs['flow_gain_0p5']['E1']['steel'].scenario.plant.flow_gain == 0.5


# ---------------------------------------------------------------- the docs' verdicts
@pytest.fixture(scope='module')
def doc():
    """Return the committed results the docs quote."""
    return results.load('calibration')


def test_no_candidate_beats_paper_lab_and_none_meets_every_claim(doc):
    # docs/calibration.md: "paper_lab stays as it was", "none holds more than ...",
    # "Why no plant meets every claim".
    assert doc['search_best_held'] <= doc['search_base_held']
    assert doc['search_best_held'] < doc['search_claims_total']
    assert max(doc['sweep_held']) < doc['sweep_claims_total']


def test_the_best_candidate_differs_from_the_base_where_the_docs_say(doc):
    # "The best are close to it (flow gain ..., pre-sliding velocity ..., the rubber's
    # damping ..., the rest within ...)": exactly the quoted dimensions changed.
    assert doc['search_best_changed'] == list(calibrate.QUOTED)
    assert doc['search_best_rest_change'] <= 100 * calibrate.CHANGED


def test_the_viscoelastic_seed_fails_the_same_claims_as_the_base(doc):
    assert doc['search_rubber_seed_fails'] == doc['search_base_fails']


def test_the_claims_the_docs_explain_are_the_ones_named(doc):
    # "... hold for no candidate of the search; E3(c) and E3(f) are set by the first impact"
    assert {'E3(c)', 'E3(f)'} <= set(doc['search_never_held'])
    # "the slowest E1 ... has already lost ..., among them E2(b) and E3(b)"
    assert {'E2(b)', 'E3(b)'} <= set(doc['sweep_e1c_slowest_lost'])


def test_paper_lab_is_the_one_flow_gain_of_the_plain_controller_claims(doc):
    # "So paper_lab sits at the one flow gain where every claim about the plain controller
    # (E1(a)/(b), E2) and about over-estimated deadtimes (E4(e)/(f)) holds, and gives up
    # E5(b), E4(b) and E1's slow settling."
    plain = {'E1(a)', 'E1(b)', 'E2(a)', 'E2(b)', 'E2(c)', 'E2(d)', 'E2(e)', 'E4(e)', 'E4(f)'}
    holding = [g for g, f in zip(doc['sweep_values'], doc['sweep_fails']) if not plain & set(f)]
    assert holding == [doc['sweep_most_held_value']] == [doc['search_base_flow_gain']]
    i = doc['sweep_values'].index(doc['sweep_most_held_value'])
    assert {'E5(b)', 'E4(b)', 'E1(c)'} <= set(doc['sweep_fails'][i])


def test_flow_gain_0p5_trades_e5b_gain_for_the_first_impact_and_e1_on_steel(doc):
    # docs/plant.md: "g = 0.5 gives E5(b) more gain ... but multiplies E3's first-impact
    # overshoot ... and makes E1 on steel ring"
    assert doc['sweep_e5b_gain_flow_gain_0p5'] > doc['sweep_e5b_gain_paper_lab']
    assert doc['e3_first_overshoot_ratio'] > 1.0
    assert (doc['e1_steel_contact_losses_flow_gain_0p5']
            > doc['e1_steel_contact_losses_paper_lab'])
