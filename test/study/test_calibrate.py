"""The calibration search: candidates, the resumable log, the report and the command."""

import json
import math

from hydro_force_control.study import calibrate
from hydro_force_control.study.calibrate import (base_values, Dimension, generation,
                                                 latin_hypercube, plant_for, prune_limit,
                                                 QUICK, rank_key, read_log, SEEDS, Settings,
                                                 SPACE, tradeoffs)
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


@pytest.mark.slow
def test_an_interrupted_search_resumes_to_the_same_candidates(tmp_path, quick):
    log = tmp_path / 'search.jsonl'
    assert main(['calibrate', '--quick', '--out', str(tmp_path), '--candidates', '2']) == 0
    first = log.read_text()
    assert len(first.splitlines()) == 3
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
    assert calibrate.STAGES[0] == ('E0', 'E1')      # the cheap experiments decide first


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
    for bad, message in ((['--sweep', 'flow_gain'], 'expected NAME=VALUE'),
                         (['--sweep', 'nothing=1'], 'is not a plant field'),
                         (['--sweep', 'environment=1'], 'not a numeric plant field'),
                         (['--sweep', 'flow_gain=a'], 'values must be numbers'),
                         (['--set', 'flow_gain=0.5'], '--set needs --sweep')):
        assert main(['calibrate', '--quick', '--out', str(tmp_path)] + bad) == 2, bad
        err = capsys.readouterr().err
        assert err.count('\n') == 1 and message in err, bad
