"""
The first-contact study: its goals on the committed results, its summary and its command.

The goals of docs/first-contact.md are asserted on docs/results/first_contact.json, the full
study's named results (milliseconds; ``make docs-check`` recomputes the study and compares): a
goal the study meets is a test, one it misses is a strict xfail (it fails the day the results
meet it), and every verdict the page states in words ("no contact loss", "never within") is a
test, so a result that falsifies the prose fails ``make test``. The summary, the report and the
command are tested on the ``--quick`` runs (four runs, seconds), which also check the behaviour
the goals rest on: the guard removes the spike of eq. (36).
"""

import contextlib
import copy
import io
import json
import math
from pathlib import Path

from hydro_force_control.plotting import pyplot
from hydro_force_control.study import compare, results
from hydro_force_control.study import first_contact_goals as goals_mod
from hydro_force_control.study import first_contact_report as report
from hydro_force_control.study import first_contact_runs as fc
from hydro_force_control.study.first_contact import DOC_BLOCKS
from hydro_force_control.tools import first_contact as cli
from hydro_force_control.tools.experiments import main as experiments_main
import pytest

RECOMMENDED = 'guard + estimation'
REFERENCE = 'eq. (36)'
R, F = fc.tag(RECOMMENDED), fc.tag(REFERENCE)
PAGE = Path(__file__).resolve().parents[2] / 'docs' / 'first-contact.md'


@pytest.fixture(scope='module')
def committed():
    return results.load('first_contact')


@pytest.fixture(scope='module')
def quick(tmp_path_factory):
    """Run ``experiments first-contact --quick`` once; return (rc, stdout, out dir, its run)."""
    out = tmp_path_factory.mktemp('first_contact')
    ran = {}

    def recording(*args, **kwargs):
        ran['study'] = real(*args, **kwargs)
        return ran['study']
    real = cli.study
    stdout = io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(stdout), \
            contextlib.redirect_stderr(io.StringIO()):
        mp.setattr(cli, 'study', recording)
        rc = experiments_main(['first-contact', '--quick', '--out', str(out), '--jobs', '1'])
    return rc, stdout.getvalue(), out, ran.get('study')


def test_the_full_study_is_the_issue_grid():
    config = fc.load_config()
    cases = fc.build_cases(config)
    grid = 3 * 2 * 2 * 2
    assert len({c.case_id for c in cases}) == grid
    assert len(cases) == grid * (len(config['controllers']) + 4)
    assert len({c.key for c in cases}) == len(cases)
    for c in cases:
        s = c.scenario
        assert s.plant.contact_position - s.plant.initial_position == pytest.approx(c.gap)
        assert s.deadtime == c.deadtime and s.target.levels == (0.0, c.target)
        k_true = s.plant.environment_stiffness
        factor = c.prior[1] if c.prior else 1.0
        k_factor = factor if c.prior and c.prior[0] == 'stiffness' else 1.0
        td_factor = factor if c.prior and c.prior[0] == 'deadtime' else 1.0
        assert s.controller.estimated_stiffness == pytest.approx(k_factor * k_true)
        assert s.controller.estimated_deadtime == pytest.approx(td_factor * c.deadtime)
        assert s.duration <= s.start_time + config['duration']['max'] + 1e-9
        if c.prior:
            assert c.controller == RECOMMENDED


# ---------------------------------------------------------------- the committed results
def test_the_committed_results_are_of_the_study_file_and_the_code(committed):
    # A change of the grid, the controllers or a goal's limit leaves the JSON stale: fail here,
    # not silently in the docs.
    config = fc.load_config()
    cases = fc.build_cases(config)
    assert committed['runs'] == len(cases)
    assert committed['cases'] == len(committed['case_names']) == len({c.case_id for c in cases})
    assert committed['controllers'] == [c['label'] for c in config['controllers']]
    assert (committed['reference'], committed['recommended']) == (REFERENCE, RECOMMENDED)
    assert committed['prior_runs'] == sum(1 for c in cases if c.prior is not None)
    assert committed['preset'] == config['preset']
    assert (committed['peak_limit'], committed['t_09_ratio_limit'], committed['stiffness_within'],
            committed['deadtime_within'], committed['steady_ratio_limit'],
            committed['steady_window']) == (fc.PEAK_LIMIT, fc.T09_RATIO_LIMIT,
                                            fc.STIFFNESS_WITHIN, fc.DEADTIME_WITHIN,
                                            fc.STEADY_RATIO_LIMIT, fc.STEADY_WINDOW)
    assert committed['estimate_tolerance'] == pytest.approx(100 * fc.ESTIMATE_TOLERANCE)
    for ctrl in committed['controllers']:
        for metric in goals_mod.CASE_METRICS:
            assert len(committed[f'{fc.tag(ctrl)}_{metric}']) == committed['cases']


def test_met_goals_the_peak_and_no_contact_loss_also_with_wrong_priors(committed):
    # docs/first-contact.md: "Goals met: the peak, no contact loss (also with wrong priors)";
    # "keeps the first-impact peak at ... with no contact loss"; "nothing loses contact".
    assert committed['peak_over_limit_cases'] == 0
    assert max(committed[f'{R}_peak_ratio']) <= committed['peak_limit']
    assert committed[f'{R}_contact_losses_total'] == 0
    assert sum(committed[f'{R}_contact_losses']) == 0
    assert committed['priors_contact_losses_total'] == 0
    for pt in committed['prior_tags']:
        assert sum(committed[f'prior_{pt}_contact_losses']) == 0


def test_no_approach_sample_of_the_guard_falls_into_the_retreat_branch(committed):
    # "No approach sample falls into the retreat branch", against eq. (36)'s share.
    assert max(committed[f'{R}_retreat_share']) == 0
    assert min(committed[f'{F}_retreat_share']) > 0


def test_the_tuned_baselines_have_no_spike_either_but_reach_0p9_f_d_later(committed):
    # "The Smith predictor and the large-B_x proxy have no spike either ... but reach 0.9 f_d
    # later" (every case, not just the medians).
    for ctrl in ('smith', 'proxy large B_x'):
        t = fc.tag(ctrl)
        assert committed[f'{t}_peak_ratio_max'] <= committed['peak_limit']
        assert min(committed[f't_09_{t}_over_{R}']) > 1.0


def test_the_time_to_0p9_f_d_is_never_within_the_limit_of_eq_36(committed):
    # The prose: "the time to 0.9 f_d is never within 1.5x of eq. (36)"; "met in 0 of 24".
    assert committed['t_09_within_limit_cases'] == 0
    assert min(committed[f't_09_{R}_over_{F}']) > committed['t_09_ratio_limit']
    assert committed['floor_exceeds_limit_cases'] + committed['floor_allows_limit_cases'] \
        == committed['cases']


def test_a_soft_prior_still_spikes_and_the_guard_stays_above_the_floor(committed):
    # "a K^_r set 4x too soft still lets the first impact reach ... f_d"; "the guard is ...x
    # above that floor"; "for a stiff block, a small target or a long deadtime the floor alone
    # exceeds 1.5x its time".
    assert committed['prior_stiffness_x0p25_peak_ratio_max'] > committed['peak_limit']
    assert min(committed[f't_09_{R}_over_floor']) > 1.0
    assert committed['floor_exceeds_limit_cases'] > 0


@pytest.mark.xfail(strict=True, reason='docs/first-contact.md, "Goals missed": the day the '
                   'results meet one, its prose is wrong')
@pytest.mark.parametrize('met,of', [
    pytest.param('t_09_within_limit_cases', 'cases', id='time to 0.9 f_d within 1.5x eq. (36)'),
    pytest.param('k_priors_within_runs', 'k_priors_runs', id='K^_r from wrong priors in 2 s'),
    pytest.param('td_priors_within_runs', 'td_priors_runs', id='T^_d from wrong priors in 3 s'),
    pytest.param('priors_steady_within_limit_runs', 'prior_runs',
                 id='steady error with wrong priors within 1.5x'),
])
def test_the_goals_the_study_misses(committed, met, of):
    assert committed[met] == committed[of]


def test_the_goals_and_the_block_read_the_limits_from_the_results(committed):
    found = {name: met for name, met, _ in goals_mod.goals(committed)}
    assert found == {
        'first-impact peak <= 1.2 f_d in every case': True,
        'no contact loss': True,
        'time to 0.9 f_d <= 1.5x that of eq. (36)': False,
        'K^_r within 15 % within 2 s of contact from priors off': False,
        'T^_d within 15 % within 3 s of the first motion from priors off': False,
        'wrong priors + estimation: no contact loss': True,
        'wrong priors + estimation: steady error <= 1.5x that with the true values': False}
    changed = dict(committed, peak_limit=1.1, t_09_ratio_limit=9.0)
    names = [name for name, _, _ in goals_mod.goals(changed)]
    assert names[0] == 'first-impact peak <= 1.1 f_d in every case'
    assert names[2] == 'time to 0.9 f_d <= 9x that of eq. (36)'
    study, render = DOC_BLOCKS['first-contact-summary']
    block = render(committed)
    assert study == 'first_contact' and '### Goals' in block
    assert all(f'| {name} |' in block for name in committed['case_names'])
    assert '<!-- gen first-contact-summary -->' in PAGE.read_text()


# ---------------------------------------------------------------- the --quick runs
def test_the_quick_command_writes_report_csv_plots_and_results_json(quick):
    rc, stdout, out, (runs, _, values) = quick
    assert rc == 0
    assert stdout.splitlines()[0].startswith('- met: first-impact peak <= 1.2 f_d')
    assert f'({len(runs)} runs)' in stdout
    data = json.loads((out / 'results.json').read_text())
    assert data['study'] == 'first_contact'
    assert {k: e['value'] for k, e in data['values'].items()} == values
    report_text = (out / 'report.md').read_text()
    for heading in ('## Goals', '## First-impact peak', '## Approach, rise and accuracy',
                    '## Wrong priors'):
        assert heading in report_text
    assert '| T_d=0.3 rubber 200 N gap 0.2 mm |' in report_text
    assert '\n'.join(goals_mod.goal_lines(values)) in report_text
    rows = (out / 'metrics.csv').read_text().splitlines()
    assert rows[0].startswith('case,controller,prior,peak_ratio')
    assert len(rows) == 1 + 2 + 2          # two controllers, two wrong priors
    for png in ('forces_gap_200um.png', 'estimates.png', 'summary.png'):
        assert (out / png).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
        assert f']({png})' in report_text
    peak = float(rows[1].split(',')[3])
    assert math.isfinite(peak) and peak > 0.0


def test_the_summary_holds_every_run_with_units_and_consistent_counts(quick):
    _, _, _, (runs, config, values) = quick
    named = goals_mod.summary((runs, config))
    assert goals_mod.plain(named) == values
    assert values['runs'] == len(runs) == 4
    assert values['cases'] == 1 and values['prior_runs'] == 2
    assert values['controllers'] == [REFERENCE, RECOMMENDED]
    assert values['priors'] == ['K^_r x4', 'T^_d x0.5']
    units = {metric: goals_mod.METRICS[metric][0] for metric in goals_mod.CASE_METRICS}
    for ctrl in values['controllers']:
        t = fc.tag(ctrl)
        m = fc.nominal(runs, ctrl)[(0.3, 'rubber', 200.0, 0.0002)]
        for metric, unit in units.items():
            assert named[f'{t}_{metric}'].unit == unit
            assert len(values[f'{t}_{metric}']) == 1
        assert values[f'{t}_peak_ratio'] == [pytest.approx(m['peak_ratio'], rel=1e-5)]
        assert values[f'{t}_retreat_share'] == [pytest.approx(100 * m['retreat_share'],
                                                              rel=1e-5, abs=1e-9)]
        assert values[f'{t}_contact_losses_total'] == m['contact_losses']
    assert named['steady_window'].unit == 's' and named['estimate_tolerance'].unit == '%'
    assert named[f'{R}_k_end'].unit == 'N/m' and named['priors_steady_rms_worst'].unit == 'N'
    cid = (0.3, 'rubber', 200.0, 0.0002)
    ref, rec = (fc.nominal(runs, c)[cid] for c in (REFERENCE, RECOMMENDED))
    assert values[f't_09_{R}_over_{F}'] == [pytest.approx(rec['t_09'] / ref['t_09'], rel=1e-5)]
    assert values['floor_exceeds_limit_cases'] + values['floor_allows_limit_cases'] == 1
    for key, named_value in named.items():
        assert named_value.what, key


def test_the_summary_follows_its_input(quick):
    # Change the runs' metrics: the counts and the worst values the docs quote must follow.
    _, _, _, (runs, config, values) = quick
    changed = copy.deepcopy(runs)
    cid = (0.3, 'rubber', 200.0, 0.0002)
    for c, r in changed.values():
        if c.controller == RECOMMENDED and c.prior is None:
            r.metrics.update(peak_ratio=2.5, contact_losses=3)
        if c.prior == ('stiffness', 4.0):
            r.metrics.update(k_converged=math.nan, contact_losses=1)
    v = goals_mod.plain(goals_mod.summary((changed, config)))
    assert values['peak_over_limit_cases'] == 0 and v['peak_over_limit_cases'] == 1
    assert v[f'{R}_peak_ratio_max'] == 2.5 and v[f'{R}_contact_losses_total'] == 3
    assert v[f'{R}_peak_ratio_worst_case'] == fc.case_name(cid)
    # A stiffness that never converges is the slowest run, and null (never) in the JSON.
    assert v['prior_stiffness_x4_k_converged_max'] is None
    assert v['prior_stiffness_x4_k_slow_runs'] == 1 and v['prior_stiffness_x4_k_slow'] == [None]
    assert v['k_priors_slowest'] is None and v['k_priors_within_runs'] == 0
    assert v['priors_contact_losses_total'] == 1
    met = {name: ok for name, ok, _ in goals_mod.goals(v)}
    assert not met['first-impact peak <= 1.2 f_d in every case']
    assert not met['wrong priors + estimation: no contact loss']


def test_the_guard_removes_the_spike_of_eq_36_on_the_quick_runs(quick):
    # The behaviour behind the goals, simulated now: eq. (36) overshoots and half of its
    # approach is in the retreat branch; the guard with estimation does neither, and its
    # estimates converge from the wrong priors.
    _, _, _, (_, _, v) = quick
    assert v[f'{R}_peak_ratio_max'] <= fc.PEAK_LIMIT and v[f'{R}_contact_losses_total'] == 0
    assert v[f'{R}_retreat_share'] == [0]
    assert v[f'{F}_peak_ratio_max'] > 1.4 and v[f'{F}_retreat_share'][0] > 20
    assert v['k_priors_within_runs'] == v['k_priors_runs'] == 1
    assert v['td_priors_within_runs'] == v['td_priors_runs'] == 1
    assert v['priors_contact_losses_total'] == 0
    assert v['priors_steady_over_limit_runs'] == 0


def test_the_report_tables_have_a_row_per_case_and_prior(quick):
    _, _, _, (_, _, v) = quick
    assert len(report.peak_table(v).splitlines()) == 2 + v['cases']
    assert len(report.prior_table(v).splitlines()) == 2 + v['prior_runs']
    timing = report.timing_table(v, report.timed_controllers(v))
    assert 'guard: contact' not in timing          # the quick set has no guard alone
    # The retreat shares are percent in the results, and show as such.
    assert f"| {v[f'{F}_retreat_share'][0]:.0f}% / 0% |" in timing


def test_plots_label_their_goal_lines_share_axes_and_print_plain_log_ticks(quick):
    _, _, _, (runs, config, _) = quick
    plt = pyplot()
    # Two blocks: two panels (the steel one empty in the quick set), one time and force axis.
    forces = report.forces_figure(runs, dict(config, environments=['rubber', 'steel']),
                                  float(config['gaps'][0]))
    estimates = report.estimates_figure(runs, config)
    summary = report.summary_figure(runs, config)
    try:
        for fig in (forces, estimates, summary):
            fig.canvas.draw()
        # The dotted 1.2 f_d line is in the legend, and every panel has the same axes.
        texts = [t.get_text() for t in forces.axes[0].get_legend().get_texts()]
        assert '1.2 f_d (peak goal)' in texts
        assert len(forces.axes) == 2
        assert len({(ax.get_xlim(), ax.get_ylim()) for ax in forces.axes}) == 1
        # The dashed goal lines of the summary are in its legends.
        legends = [[t.get_text() for t in ax.get_legend().get_texts()] for ax in summary.axes]
        assert 'goal 1.2' in legends[0] and 'goal 1.5' in legends[1]
        # The grey band of the estimates is in their legends.
        for ax in estimates.axes:
            assert 'within 15%' in [t.get_text() for t in ax.get_legend().get_texts()]
        # Log axes label their ticks with plain numbers, not mathtext powers (2 x 10^0).
        for ax in estimates.axes + summary.axes:
            labels = [t.get_text() for t in ax.get_yticklabels(minor=False)
                      + ax.get_yticklabels(minor=True) if t.get_text()]
            assert labels, ax.get_ylabel()
            assert all('$' not in label for label in labels), labels
            assert all(float(label) > 0.0 for label in labels), labels
    finally:
        for fig in (forces, estimates, summary):
            plt.close(fig)


def test_bad_command_lines_exit_2_with_one_line(tmp_path, capsys):
    assert experiments_main(['first-contact', '--jobs', '0', '--out', str(tmp_path)]) == 2
    bad = tmp_path / 'bad.yaml'
    bad.write_text('controllers: []\n')
    assert experiments_main(['first-contact', '--config', str(bad), '--out',
                             str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith('first-contact: error:') and "missing key 'preset'" in err[-1]
    assert experiments_main(['first-contact', '--quick', '--preset', 'moon', '--out',
                             str(tmp_path)]) == 2
    assert "unknown preset 'moon'" in capsys.readouterr().err
    # `make docs` is the only writer of the docs: the command has no --doc any more.
    with pytest.raises(SystemExit) as exit_info:
        experiments_main(['first-contact', '--quick', '--doc', 'page.md'])
    assert exit_info.value.code == 2
    assert 'unrecognized arguments: --doc' in capsys.readouterr().err


@pytest.mark.slow
def test_compare_the_guard_with_estimation_is_best_or_within_5_percent():
    # One of the 24 cases of the comparison (docs/first-contact.md: 22 of 24), every controller.
    config = compare.load_config()
    cases = [c for c in compare.build_cases(config)
             if (c.group, c.case, c.ratio) == ('deadtime_sweep', 'steel', 1.5)]
    runs = compare.run_cases(cases, jobs=1)
    winners, _ = compare.verdict(runs)
    near, misses = compare.near_best(winners, 'paper (36) + guard + estimation')
    assert near == 1, misses
