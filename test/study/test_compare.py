"""The controller comparison: the set of runs, the score, the summary, the report, the CLI."""

import dataclasses
import json
import math

from hydro_force_control.sim.plant import PlantParams
from hydro_force_control.study import compare, results as study_results
from hydro_force_control.tools import compare as compare_tool
from hydro_force_control.tools.experiments import main as experiments_main
import pytest

ALL_CONTROLLERS = ('paper (36)', 'paper (13)', 'paper (36) + guard + estimation',
                   'proxy large B_x', 'smith', 'admittance', 'pi')
KEYS = ('eq36', 'eq13', 'guard', 'proxy_large_bx', 'smith', 'admittance', 'pi')
# The cases of the quick set (config/compare.yaml, section quick) as summary key fragments.
QUICK_TAGS = ('e3_rubber_td_0p3', 'td_sweep_rubber_x0p5', 'td_sweep_rubber_x1p5',
              'kr_sweep_steel_x0p5', 'kr_sweep_steel_x2', 'chirp')


def test_every_registered_algorithm_takes_part(monkeypatch):
    from hydro_force_control import algorithms
    entry = algorithms.ALGORITHMS['pi']
    monkeypatch.setitem(algorithms.ALGORITHMS, 'pi_copy', entry)
    config = compare.load_config(quick=True)
    labels = [c['label'] for c in config['controllers']]
    assert labels == list(ALL_CONTROLLERS) + ['pi_copy']
    assert {c.controller for c in compare.build_cases(config)} == {*ALL_CONTROLLERS, 'pi_copy'}


@pytest.fixture(scope='module')
def quick(tmp_path_factory):
    """Run the quick comparison once the way the command does; yield (out dir, runs, note)."""
    out = tmp_path_factory.mktemp('compare')
    runs, note = compare_tool.compare(out, quick=True, jobs=2)
    yield out, runs, note


def test_full_set_is_every_controller_on_every_case():
    cases = compare.build_cases(compare.load_config())
    # 3 E3 cases + 2 sweeps x 2 environments x 5 ratios + 1 chirp, per controller.
    assert len(cases) == len(ALL_CONTROLLERS) * (3 + 2 * 2 * 5 + 1)
    assert len({c.key for c in cases}) == len(cases)
    assert {c.controller for c in cases} == set(ALL_CONTROLLERS)
    # Every run has its own summary key (case tag, controller key).
    assert len({(compare.case_tag(c), compare.controller_key(c)) for c in cases}) == len(cases)
    assert {compare.controller_key(c) for c in cases} == set(KEYS)
    for c in cases:
        p = c.scenario.controller
        k_true = PlantParams.preset('paper_lab',
                                    environment=c.scenario.plant.environment).environment_stiffness
        assert c.scenario.plant == PlantParams.preset('paper_lab',
                                                      environment=c.scenario.plant.environment)
        if c.group == 'deadtime_sweep':
            assert c.scenario.deadtime == 0.3
            assert p.estimated_deadtime == pytest.approx(0.3 * c.ratio)
            assert p.estimated_stiffness == k_true
        elif c.group == 'stiffness_sweep':
            assert p.estimated_deadtime == c.scenario.deadtime == 0.3
            assert p.estimated_stiffness == pytest.approx(c.ratio * k_true)
        else:
            assert p.estimated_deadtime == c.scenario.deadtime
            assert p.estimated_stiffness == 5e5      # the paper's value on both environments
    chirps = [c for c in cases if c.group == 'E5b']
    assert len(chirps) == len(ALL_CONTROLLERS)
    assert all(c.scenario.deadtime == 0.6 and c.scenario.target.kind == 'chirp' for c in chirps)
    steel = {c.case for c in cases if c.group != 'E5b' and c.scenario.plant.environment == 'steel'}
    assert steel == {'steel T_d=0.6', 'steel'}


def test_controllers_can_be_restricted_and_unknown_ones_are_named():
    cases = compare.build_cases(compare.load_config(quick=True), controllers=['pi'])
    assert {c.controller for c in cases} == {'pi'}
    assert all(c.scenario.algorithm == 'pi' for c in cases)
    with pytest.raises(ValueError, match=r"unknown controllers \['lqr'\]"):
        compare.build_cases(compare.load_config(quick=True), controllers=['lqr'])


def test_score_ranks_contact_losses_below_any_error():
    bouncing = {'contact_losses': 1, 'steady_rms_max': 1.0, 'tracking_rms': 1.0}
    calm = {'contact_losses': 0, 'steady_rms_max': 500.0, 'tracking_rms': 500.0}
    never = {'contact_losses': 0, 'steady_rms_max': math.nan, 'tracking_rms': 1.0}
    assert compare.score(calm) < compare.score(bouncing)
    assert compare.score(calm) < compare.score(never)
    assert compare.score(calm, chirp=True) < compare.score(bouncing, chirp=True)


# ---------------------------------------------------------------- the command's files
def test_quick_compare_writes_report_tables_plots_csv_and_results(quick):
    out, runs, note = quick
    assert note is None
    report = (out / 'report.md').read_text()
    for heading in ('## Verdict', '## Tuning applied', '## E3', '## Deadtime estimate error',
                    '## Stiffness estimate error', '## E5(b)'):
        assert heading in report
    for column in ('settle max (s)', 'steady RMS max (N)', 'oscillation (N)', 'contact losses',
                   'tracking RMS (N)', 'gain 0.25 Hz'):
        assert column in report
    assert '| controller \\ T^_d/T_d | 0.5 | 1.5 |' in report
    assert '| controller \\ K^_r/K_r | 0.5 | 2 |' in report
    for name in ALL_CONTROLLERS:
        assert f'| {name} |' in report
    # The report's verdict is the verdict of the ranking (the docs' block renders the same).
    assert '\n'.join(compare.verdict(runs)[1]) in report
    for group in compare.GROUPS:
        png = out / f'compare_{group}.png'
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
        assert f'](compare_{group}.png)' in report
    rows = (out / 'metrics.csv').read_text().splitlines()
    assert rows[0].startswith('group,case,ratio,controller,settling_time_max')
    assert len(rows) == 1 + len(ALL_CONTROLLERS) * len(QUICK_TAGS)
    data = json.loads((out / 'results.json').read_text())
    assert data == study_results.to_data('compare', compare.summary(runs))


def test_the_stabilizer_keeps_contact_where_eq_13_bounces(quick):
    # The paper's central claim (Sec. 5.5, E3): at T_d = 0.3 s, B_x = 1e4, (13) alone makes the
    # rod bounce off the block and (36) does not. A robust relation, not a calibrated number.
    _, runs, _ = quick
    e3 = {c.controller: r.metrics for c, r in runs.values() if c.group == 'E3'}
    assert e3['paper (36)']['contact_losses'] == 0 < e3['paper (13)']['contact_losses']
    assert e3['paper (36)']['oscillation_max'] < 0.5 * e3['paper (13)']['oscillation_max']


def test_bad_command_lines_exit_2(tmp_path, capsys):
    assert compare_tool.main(['--jobs', '0', '--out', str(tmp_path)]) == 2
    assert compare_tool.main(['--quick', '--controllers', 'lqr', '--out', str(tmp_path)]) == 2
    assert 'unknown controllers' in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:      # docs are written by `make docs` only
        compare_tool.main(['--quick', '--doc', 'docs/comparison.md', '--out', str(tmp_path)])
    assert exc.value.code == 2


def test_a_restricted_run_reports_and_says_why_it_writes_no_results(tmp_path, capsys):
    out = tmp_path / 'pi'
    assert experiments_main(['compare', '--quick', '--controllers', 'pi', '--jobs', '2',
                             '--out', str(out)]) == 0
    err = capsys.readouterr().err
    assert 'no results.json' in err and 'eq36' in err
    assert (out / 'report.md').exists() and not (out / 'results.json').exists()


# ---------------------------------------------------------------- the summary (quick runs)
def test_summary_has_units_and_counts_consistent_with_the_runs(quick):
    _, runs, _ = quick
    values = compare.summary(runs)
    assert all(isinstance(v, study_results.Value) and v.what for v in values.values())
    assert {v.unit for v in values.values()} <= {'', 'N', 's', '%'}
    assert values['runs'].value == len(runs) == len(ALL_CONTROLLERS) * len(QUICK_TAGS)
    assert values['cases'].value == len(QUICK_TAGS) == len(values['ranking'].value)
    assert values['controller_keys'].value == list(KEYS)
    # Every case has one winner; every run is ranked once.
    assert sum(values[f'{k}_best_cases'].value for k in KEYS) == len(QUICK_TAGS)
    for row in values['ranking'].value:
        assert sorted(r['controller'] for r in row['runs']) == sorted(ALL_CONTROLLERS)
    for key, label in zip(KEYS, ALL_CONTROLLERS):
        mine = [r.metrics['contact_losses'] for c, r in runs.values() if c.controller == label]
        assert values[f'{key}_contact_losses'].value == sum(mine)
        assert values[f'{key}_lost_contact_cases'].value == sum(1 for n in mine if n)
        assert values[f'{key}_near_best_cases'].value >= values[f'{key}_best_cases'].value
    by_run = {(compare.case_tag(c), compare.controller_key(c)): r.metrics
              for c, r in runs.values()}
    for tag in QUICK_TAGS[:-1]:
        v = values[f'eq36_steady_rms_{tag}']
        assert v.unit == 'N' and v.value == by_run[tag, 'eq36']['steady_rms_max']
        best = values[f'best_baseline_{tag}'].value
        assert best in ('proxy large B_x', 'smith', 'admittance', 'pi')
    assert values['guard_tracking_rms_chirp'].value == by_run['chirp', 'guard']['tracking_rms']
    # A value of a case the quick set does not have is left out, not invented.
    assert 'eq36_steady_rms_e3_steel_td_0p6' not in values
    assert 'eq36_steady_rms_halved_rubber' in values and 'eq36_steady_rms_halved_steel' in values


def _with(runs, tag, key, **metrics):
    """Return ``runs`` with the metrics of run (tag, key) updated by ``metrics``."""
    out = {}
    for k, (c, r) in runs.items():
        if (compare.case_tag(c), compare.controller_key(c)) == (tag, key):
            r = dataclasses.replace(r, metrics={**r.metrics, **metrics})
        out[k] = (c, r)
    return out


def test_summary_follows_the_runs(quick):
    _, runs, _ = quick
    before = compare.summary(runs)
    # (36) losing contact in E3 ranks it last there and is counted.
    after = compare.summary(_with(runs, 'e3_rubber_td_0p3', 'eq36', contact_losses=2))
    assert after['eq36_lost_contact_cases'].value == before['eq36_lost_contact_cases'].value + 1
    row = next(r for r in after['ranking'].value if r['case'] == 'rubber T_d=0.3')
    losing = [r for r in row['runs'] if r['contact_losses'] > 0]
    assert row['runs'][-len(losing):] == losing
    assert 'paper (36)' in [r['controller'] for r in losing]
    assert after['first_to_touch_e3_rubber_td_0p3'].value != 'paper (36)'
    # (36) with no steady error and no contact loss wins the case.
    case = 'steel K^_r/K_r=2'
    won = next(r for r in before['ranking'].value if r['case'] == case)['runs'][0]
    after = compare.summary(_with(runs, 'kr_sweep_steel_x2', 'eq36', steady_rms_max=0.0,
                                  contact_losses=0))
    assert after['eq36_steady_rms_kr_sweep_steel_x2'].value == 0.0
    row = next(r for r in after['ranking'].value if r['case'] == case)
    assert row['runs'][0] == {'controller': 'paper (36)', 'value': 0.0, 'contact_losses': 0}
    assert after['eq36_best_cases'].value == (before['eq36_best_cases'].value
                                              + (won['controller'] != 'paper (36)'))


def test_summary_needs_every_controller_it_names(quick):
    _, runs, _ = quick
    without = {k: cr for k, cr in runs.items() if cr[0].controller != 'smith'}
    with pytest.raises(ValueError, match='no runs of smith'):
        compare.summary(without)


def test_the_docs_verdict_block_renders_the_committed_ranking_like_the_report(quick):
    _, runs, _ = quick
    # Through JSON (6 significant digits) the block says what the report says.
    data = study_results.to_data('compare', compare.summary(runs))
    values = {k: e['value'] for k, e in json.loads(study_results.dumps(data))['values'].items()}
    _, render = compare.DOC_BLOCKS['compare-verdict']
    assert render(values) == '\n'.join(compare.verdict(runs)[1])


# ---------------------------------------------------------------- what docs/comparison.md says
@pytest.fixture(scope='module')
def committed():
    return study_results.load('compare')


def test_doc_the_paper_controller_and_the_guard_never_lose_contact_and_eq13_always(committed):
    # "(36) ... never loses contact", "loses contact in none of the cases", the guard "never
    # loses contact", "(13) alone bounces off the block in every case".
    assert committed['eq36_contact_losses'] == committed['eq36_lost_contact_cases'] == 0
    assert committed['guard_contact_losses'] == 0
    assert committed['eq13_lost_contact_cases'] == committed['cases']


def test_doc_a_baseline_wins_at_0p6_s_and_with_halved_estimates(committed):
    for env in ('rubber', 'steel'):
        assert (committed[f'best_baseline_steady_rms_e3_{env}_td_0p6']
                < committed[f'eq36_steady_rms_e3_{env}_td_0p6'])
        best, eq36 = (committed[f'{who}_steady_rms_halved_{env}']
                      for who in ('best_baseline', 'eq36'))
        assert all(b < p for b, p in zip(best, eq36)) and len(best) == 2
        # "favour Smith and large B_x"
        for sweep in ('td_sweep', 'kr_sweep'):
            assert committed[f'best_baseline_{sweep}_{env}_x0p5'] in ('smith', 'proxy large B_x')


def test_doc_who_settles_and_who_touches_first(committed):
    # At 0.3 s (36) is "the only one of the paper's controllers and the baselines that settles
    # any plateau", "its guarded extension settles more"; at 0.6 s "no controller but the
    # guarded extension settles"; (36) "touches the block first among the controllers that keep
    # contact".
    assert committed['settling_controllers_e3_rubber_td_0p3'] == [compare.PAPER_LABEL,
                                                                  compare.GUARD_LABEL]
    assert (committed['guard_plateaus_settled_e3_rubber_td_0p3']
            > committed['eq36_plateaus_settled_e3_rubber_td_0p3'])
    for env in ('rubber', 'steel'):
        assert committed[f'settling_controllers_e3_{env}_td_0p6'] == [compare.GUARD_LABEL]
    assert committed['first_to_touch_e3_rubber_td_0p3'] == compare.PAPER_LABEL


def test_doc_the_paper_controller_stays_best_with_over_estimates(committed):
    assert committed['eq36_beats_baselines_over_estimates'] == len(
        committed['over_estimate_cases']) == 4


def test_doc_chirp_smith_against_the_paper_controller(committed):
    # "Smith has a lower tracking RMS than (36) ..., but less gain at 0.25 Hz. (36) keeps the
    # highest gain of the paper's controllers and the baselines that keep contact at 0.25-0.4 Hz"
    assert committed['smith_tracking_rms_chirp'] < committed['eq36_tracking_rms_chirp']
    assert committed['smith_gain_0p25hz_chirp'] < committed['eq36_gain_0p25hz_chirp']
    rivals = [k for k in committed['controller_keys']
              if k != 'guard' and committed[f'{k}_contact_losses_chirp'] == 0]
    assert 'eq36' in rivals
    for f in ('0p25', '0p4'):
        assert committed[f'eq36_gain_{f}hz_chirp'] == max(committed[f'{k}_gain_{f}hz_chirp']
                                                          for k in rivals)


def test_doc_the_guard_misses_only_halved_estimate_cases(committed):
    # "it misses N (...): it learns the true values and then behaves as with them, where the
    # baselines' halved estimates happen to suit this valve"
    assert committed['guard_missed_count'] == len(committed['guard_missed_cases'])
    assert committed['guard_near_best_cases'] + committed['guard_missed_count'] \
        == committed['cases']
    assert all(name.endswith('=0.5') for name in committed['guard_missed_cases'])
