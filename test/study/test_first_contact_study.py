"""
The first-contact study: its command (quick set) and its goals on a few fast cases.

The goals are those of docs/first-contact.md. Each test runs the study's own cases (the same
scenarios as the full study, a reduced grid: T_d = 0.3 s and the 0.2 mm gap) and asserts the
goal on the numbers; a goal the study misses is a strict xfail whose reason quotes the measured
value, so it fails the day it is met.
"""

import math

from hydro_force_control.plotting import pyplot
from hydro_force_control.study import compare, first_contact as fc
from hydro_force_control.tools.experiments import main as experiments_main
import pytest

RECOMMENDED = 'guard + estimation'
REFERENCE = 'eq. (36)'


def reduced_config(**changes):
    """Return the study's configuration on a fast grid: T_d = 0.3 s, 0.2 mm, both blocks."""
    config = fc.load_config()
    config.update(deadtimes=[0.3], environments=['rubber', 'steel'], targets=[200.0, 500.0],
                  gaps=[0.0002])
    config['controllers'] = [c for c in config['controllers']
                             if c['label'] in (REFERENCE, 'guard', RECOMMENDED)]
    config.update(changes)
    return config


@pytest.fixture(scope='module')
def runs():
    config = reduced_config()
    return fc.run_cases(fc.build_cases(config), config, jobs=1), config


def nominal(results, controller):
    return {c.case_id: r.metrics for c, r in results.values()
            if c.controller == controller and c.prior is None}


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


# ---------------------------------------------------------------- the goals
def test_first_impact_peak_within_1p2_f_d_and_no_contact_loss(runs):
    results, _ = runs
    for controller in ('guard', RECOMMENDED):
        for cid, m in nominal(results, controller).items():
            assert m['peak_ratio'] <= fc.PEAK_LIMIT, (controller, cid, m['peak_ratio'])
            assert m['contact_losses'] == 0, (controller, cid)
    # Eq. (36) on the same cases: the spike the guard removes (the test can fail).
    assert min(m['peak_ratio'] for m in nominal(results, REFERENCE).values()) > 1.4


def test_the_guard_keeps_the_approach_out_of_the_retreat_branch(runs):
    results, _ = runs
    for cid, m in nominal(results, RECOMMENDED).items():
        assert m['retreat_share'] < 0.02, cid
    assert max(m['retreat_share'] for m in nominal(results, REFERENCE).values()) > 0.2


@pytest.mark.xfail(strict=True, reason='study (paper_lab): time to 0.9 f_d of the guard with '
                   'estimation is 1.6-3.5x that of eq. (36) at T_d = 0.3 s, 0.2 mm (1.2-1.9 s '
                   'against 0.54-0.75 s), 1.6-8.4x over all 24 cases; the physical floor of a '
                   'peak <= 1.2 f_d is 0.85-1.6x here and above 1.5x in 15 of 24 cases')
def test_time_to_0p9_f_d_at_most_1p5_times_that_of_eq_36(runs):
    results, _ = runs
    ref = nominal(results, REFERENCE)
    for cid, m in nominal(results, RECOMMENDED).items():
        assert m['t_09'] <= fc.T09_RATIO_LIMIT * ref[cid]['t_09'], cid


def test_estimates_from_wrong_priors_converge_in_time(runs):
    results, _ = runs
    priors = [(c, r.metrics) for c, r in results.values() if c.prior is not None]
    assert len(priors) == 4 * 4
    for c, m in priors:
        if c.prior[0] == 'stiffness':
            assert m['k_converged'] <= fc.STIFFNESS_WITHIN, (c.key, m['k_converged'])
            assert abs(m['k_error']) <= fc.ESTIMATE_TOLERANCE
        else:
            assert m['td_converged'] <= fc.DEADTIME_WITHIN, (c.key, m['td_converged'])
            assert abs(m['td_error']) <= fc.ESTIMATE_TOLERANCE


def test_wrong_priors_with_estimation_keep_contact_and_the_steady_error(runs):
    results, _ = runs
    true = nominal(results, RECOMMENDED)
    for c, r in results.values():
        if c.prior is None:
            continue
        assert r.metrics['contact_losses'] == 0, c.key
        assert r.metrics['steady_rms'] <= fc.STEADY_RATIO_LIMIT * true[c.case_id]['steady_rms'], \
            (c.key, r.metrics['steady_rms'], true[c.case_id]['steady_rms'])


def test_goals_summarise_the_same_numbers(runs):
    results, config = runs
    found = {name: (met, figures) for name, met, figures in fc.goals(results, config)}
    assert found['first-impact peak <= 1.2 f_d in every case'][0]
    assert found['no contact loss'][0]
    assert not found['time to 0.9 f_d <= 1.5x that of eq. (36)'][0]
    assert 'physical floor' in found['time to 0.9 f_d <= 1.5x that of eq. (36)'][1]


@pytest.mark.parametrize('case', [('E3', 'steel T_d=0.6', None),
                                  ('deadtime_sweep', 'steel', 1.5),
                                  ('stiffness_sweep', 'rubber', 2.0)])
def test_compare_the_guard_with_estimation_is_best_or_within_5_percent(case):
    # Three of the 24 cases of the comparison (the goal: 22 of 24), every controller.
    config = compare.load_config()
    cases = [c for c in compare.build_cases(config) if (c.group, c.case, c.ratio) == case]
    results = compare.run_cases(cases, jobs=1)
    winners, _ = compare.verdict(results)
    near, misses = compare.near_best(winners, 'paper (36) + guard + estimation')
    assert near == 1, misses


# ---------------------------------------------------------------- the command
def test_quick_study_writes_report_csv_plots_and_the_doc_block(tmp_path):
    doc = tmp_path / 'page.md'
    doc.write_text(f'# Page\n\nprose\n\n{fc.DOC_BEGIN}\nold\n{fc.DOC_END}\nmore\n')
    out = tmp_path / 'out'
    rc = experiments_main(['first-contact', '--quick', '--out', str(out), '--jobs', '1',
                           '--doc', str(doc)])
    assert rc == 0
    report = (out / 'report.md').read_text()
    for heading in ('## Goals', '## First-impact peak', '## Approach, rise and accuracy',
                    '## Wrong priors'):
        assert heading in report
    assert '| T_d=0.3 rubber 200 N gap 0.2 mm |' in report
    rows = (out / 'metrics.csv').read_text().splitlines()
    assert rows[0].startswith('case,controller,prior,peak_ratio')
    assert len(rows) == 1 + 2 + 2          # two controllers, two wrong priors
    for png in ('forces_gap_200um.png', 'estimates.png', 'summary.png'):
        assert (out / png).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
        assert f']({png})' in report
    text = doc.read_text()
    assert text.startswith('# Page\n\nprose\n\n') and text.endswith(f'{fc.DOC_END}\nmore\n')
    assert 'old' not in text and '### Goals' in text and '(out/report.md)' in text
    peak = float(rows[1].split(',')[3])
    assert math.isfinite(peak) and peak > 0.0


def test_plots_label_their_goal_lines_share_axes_and_print_plain_log_ticks(runs):
    results, config = runs
    assert any(c.prior is not None for c, _ in results.values())
    plt = pyplot()
    forces = fc.forces_figure(results, config, float(config['gaps'][0]))
    estimates = fc.estimates_figure(results, config)
    summary = fc.summary_figure(results, config)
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


def one_case(deadtime, environment, target, prior, gap=0.0002):
    """Return the metrics of the recommended controller on one case, with and without prior."""
    config = reduced_config(deadtimes=[deadtime], environments=[environment], targets=[target],
                            gaps=[gap])
    config['controllers'] = [c for c in config['controllers'] if c['label'] == RECOMMENDED]
    config['priors'] = {prior[0]: [prior[1]]}
    results = fc.run_cases(fc.build_cases(config), config, jobs=1)
    by_prior = {c.prior: r.metrics for c, r in results.values()}
    return by_prior[prior], by_prior[None]


# Goals the full study misses, each on one of its cases (the numbers are the study's; the runs
# are deterministic).
@pytest.mark.xfail(strict=True, reason='study (paper_lab): from K^_r x4 the estimate needs '
                   '2.0-4.3 s after contact in 9 of 24 runs, 2.36 s at T_d = 0.6 s on steel '
                   '(200 N): the guard, 4x too careful, lets the force rise slowly above the '
                   '60 N contact threshold')
def test_stiffness_from_x4_within_2_s_at_0p6_s_on_steel():
    m, _ = one_case(0.6, 'steel', 200.0, ('stiffness', 4.0))
    assert m['k_converged'] <= fc.STIFFNESS_WITHIN


@pytest.mark.xfail(strict=True, reason='study (paper_lab): from T^_d x2 the estimate needs '
                   '3.3 s after the first motion at T_d = 1.2 s on steel (200 N, 0.2 mm), '
                   '9.7-42 s in four 5 mm cases, where the free-motion reading sits at +15 %')
def test_deadtime_from_x2_within_3_s_at_1p2_s_on_steel():
    m, _ = one_case(1.2, 'steel', 200.0, ('deadtime', 2.0))
    assert m['td_converged'] <= fc.DEADTIME_WITHIN


@pytest.mark.xfail(strict=True, reason='study (paper_lab): with K^_r x0.25 the first impact '
                   'reaches 2.2 f_d before the estimate is known, and the steady error is 1.6x '
                   'that with the true value at T_d = 1.2 s on steel (200 N: 13.4 N against '
                   '8.4 N); 12 of 96 runs with wrong priors miss the 1.5x')
def test_steady_error_from_x0p25_within_1p5_times_at_1p2_s_on_steel():
    m, true = one_case(1.2, 'steel', 200.0, ('stiffness', 0.25))
    assert m['steady_rms'] <= fc.STEADY_RATIO_LIMIT * true['steady_rms']


def test_the_study_page_has_the_markers_the_command_rewrites():
    from pathlib import Path
    text = (Path(__file__).resolve().parents[2] / 'docs' / 'first-contact.md').read_text()
    assert fc.DOC_BEGIN in text and fc.DOC_END in text
    assert '### Goals' in text.split(fc.DOC_BEGIN, 1)[1]
