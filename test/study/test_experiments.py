"""
The paper's qualitative outcomes (design note section 5 table) as tests on the simulated runs.

One plant preset (``paper_lab``) for all experiments; every run comes from the experiment files
in ``config/scenarios``. The thresholds are the paper's words turned into numbers: "bounces" is
repeated loss of contact, "converges" is settling into the 5 % band and staying there.

The runs are the study ``experiments`` of ``study.results`` (E0-E5 and the scorecard), run once
per session by ``results.run_study`` and shared with ``make docs-check``: no test here simulates
an experiment again.
"""

from dataclasses import replace
import json
import math

from hydro_force_control.sim.simulation import simulate
from hydro_force_control.study import results
from hydro_force_control.study.experiments import summary
from hydro_force_control.study.scorecard import claim_ids
from hydro_force_control.tools.experiments import main
import numpy as np
import pytest

pytestmark = pytest.mark.slow


@pytest.fixture(scope='module')
def study():
    # The arguments of results.fresh_data's call (name, jobs): functools.cache keys on them as
    # given, so a session with make docs-check's test shares this run.
    return results.run_study('experiments', 2)


@pytest.fixture(scope='module')
def runs(study):
    by_id = {exp_id: {r.label: r for r in ran} for exp_id, ran in study.ran.items()}
    return by_id.__getitem__


@pytest.fixture(scope='module')
def scorecard(study):
    return {r.claim.id: r for r in study.claims}


def plateau(result, start):
    return next(p for p in result.metrics['plateaus'] if abs(p['start'] - start) < 1e-6)


def steady_position(result, t0, t1):
    tr = result.trace
    return float(np.mean(tr.position[(tr.t >= t0) & (tr.t < t1)]))


# ---------------------------------------------------------------- E0
def test_e0_motion_starts_about_30_ms_after_the_command_both_ways(runs):
    for label in ('u=-1', 'u=+1'):
        delays = runs('E0')[label].metrics['onset_delays']
        assert len(delays) == 1
        assert 0.02 <= delays[0] <= 0.04, (label, delays)


# ---------------------------------------------------------------- E1
@pytest.mark.parametrize('env, swing_mm', [('rubber', 1.0), ('steel', 0.5)])
def test_e1_converges_on_rubber_and_steel_with_the_same_parameters(runs, env, swing_mm):
    r = runs('E1')[env]
    m = r.metrics
    assert m['contact_losses'] == 0
    for p in m['plateaus'][1:]:                 # the 500 N steps at 7, 12 and 17 s
        assert p['settling_time'] < 1.0, p      # paper: 0.5-1.0 s
        assert p['steady_rms'] < 10.0, p
    # Paper: the position varies by ~1.0 mm on rubber and ~0.5 mm on steel for 500 N.
    swing = 1e3 * (steady_position(r, 10.0, 12.0) - steady_position(r, 15.0, 17.0))
    assert swing == pytest.approx(swing_mm, rel=0.2)


# ---------------------------------------------------------------- E2
def good(result, settle=2.5):
    m = result.metrics
    return (m['contact_losses'] == 0 and not math.isnan(m['settling_time_max'])
            and m['settling_time_max'] < settle)


def test_e2_at_0p3s_a_larger_proxy_viscosity_converges_and_5e4_is_good(runs):
    e2 = runs('E2')
    assert e2['Td=0.3 Bx=1e4'].metrics['contact_losses'] >= 3          # bounces
    assert good(e2['Td=0.3 Bx=5e4'])
    slow, fast = e2['Td=0.3 Bx=1e5'].metrics, e2['Td=0.3 Bx=5e4'].metrics
    assert slow['contact_losses'] == 0 and slow['steady_rms_max'] < 10.0
    assert slow['settling_time_max'] > fast['settling_time_max']      # stable but slower


def test_e2_at_0p6s_tuning_the_proxy_viscosity_alone_gives_no_good_response(runs):
    e2 = runs('E2')
    for bx in ('1e4', '5e4', '1e5'):
        assert not good(e2[f'Td=0.6 Bx={bx}']), bx


# ---------------------------------------------------------------- E3
def test_stabilizer_prevents_bouncing_at_0p3s_deadtime(runs):
    e3 = runs('E3')
    assert e3['Td=0.3 no stabilizer'].metrics['contact_losses'] >= 5
    assert e3['Td=0.3'].metrics['contact_losses'] == 0
    assert e3['Td=0.3'].metrics['steady_rms_max'] < 15.0


def test_stabilizer_keeps_contact_at_0p6_and_1p2s_and_on_steel(runs):
    e3 = runs('E3')
    for label in ('Td=0.6', 'Td=1.2', 'Td=0.6 steel'):
        m = e3[label].metrics
        assert m['contact_losses'] == 0, label
        assert m['relief_fraction'] == 0.0, label          # does not run into the reliefs


def test_longer_deadtime_is_less_accurate(runs):
    e3 = runs('E3')
    rms = [e3[label].metrics['steady_rms_max'] for label in ('Td=0.3', 'Td=0.6', 'Td=1.2')]
    assert rms[0] < rms[1] < rms[2]


def test_1p2s_oscillates_larger_and_slower_but_does_not_diverge(runs):
    e3 = runs('E3')
    size, crossings = {}, {}
    for label in ('Td=0.6', 'Td=1.2'):
        tr = e3[label].trace
        err = (tr.f - tr.f_d)[tr.t >= 7.0]
        size[label] = float(np.mean(np.abs(err)))
        crossings[label] = int(np.count_nonzero(np.diff(np.sign(err)) != 0))
        # Not diverging: over the last 2 s the error is below a fifth of the 500 N step.
        assert np.max(np.abs(tr.f - tr.f_d)[tr.t >= 20.0]) < 100.0, label
    assert size['Td=1.2'] > size['Td=0.6']                 # larger
    assert crossings['Td=1.2'] < crossings['Td=0.6']       # slower
    assert (e3['Td=1.2'].metrics['first_overshoot_pct']
            > e3['Td=0.6'].metrics['first_overshoot_pct'])


def test_rod_velocity_stays_within_the_stabilizer_bounds(runs):
    e3 = runs('E3')
    for label in ('Td=0.3', 'Td=0.6', 'Td=1.2', 'Td=0.6 steel'):
        r = e3[label]
        c = r.scenario.controller
        assert r.metrics['max_abs_velocity'] <= max(-c.velocity_bound_min, c.velocity_bound_max)
        on = r.trace.active
        assert np.all(r.trace.v_x[on] >= c.velocity_bound_min)
        assert np.all(r.trace.v_x[on] <= c.velocity_bound_max)


def test_steel_at_0p6s_is_stable_with_more_overshoot_than_rubber(runs):
    e3 = runs('E3')
    assert (e3['Td=0.6 steel'].metrics['overshoot_max_pct']
            > e3['Td=0.6'].metrics['overshoot_max_pct'])


# ---------------------------------------------------------------- E4
def test_e4_underestimated_deadtime_oscillates(runs):
    e4 = runs('E4')
    assert e4['Td=0.3 est=0.0'].metrics['contact_losses'] >= 3
    # Just under T_d, the step at 17 s overshoots more than with the right estimate.
    assert (plateau(e4['Td=0.3 est=0.1'], 17.0)['overshoot_pct']
            > plateau(e4['Td=0.3 est=0.3'], 17.0)['overshoot_pct'] + 5.0)
    assert (plateau(e4['Td=0.6 est=0.3'], 17.0)['overshoot_pct']
            > plateau(e4['Td=0.6 est=0.6'], 17.0)['overshoot_pct'] + 5.0)


@pytest.mark.parametrize('td, estimates', [
    (0.3, (0.3, 0.4, 0.5, 0.6)), (0.6, (0.6, 0.7, 0.8, 0.9))])
def test_e4_overestimated_deadtime_leaves_a_steady_error_at_13_to_17s(runs, td, estimates):
    e4 = runs('E4')
    bias = [abs(plateau(e4[f'Td={td} est={e}'], 12.0)['steady_bias']) for e in estimates]
    assert all(b > a for a, b in zip(bias, bias[1:])), bias
    assert bias[-1] > 2.0 * bias[0]


def test_e4_error_is_smallest_near_the_true_deadtime(runs):
    e4 = runs('E4')
    estimates = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
    # Error over the three 500 N steps (the first plateau is dominated by the first impact).
    score = {e: sum(plateau(e4[f'Td=0.3 est={e}'], t)['steady_rms'] for t in (7.0, 12.0, 17.0))
             for e in estimates}
    best = min(score, key=score.get)
    assert abs(best - 0.3) <= 0.1 + 1e-9, score


# ---------------------------------------------------------------- E5
def test_e5_controller_13_without_deadtime_tracks_the_chirp_closely(runs):
    r = runs('E5')['(a) controller 13, no deadtime']
    for c in r.metrics['chirp']:
        assert 0.9 <= c['gain'] <= 1.1, c
        assert c['phase_deg'] > -30.0, c


def test_e5_stabilizer_at_0p6s_lags_loses_gain_above_0p25hz_and_stays_stable(runs):
    r = runs('E5')['(b) stabilizer, Td=0.6']
    cycles = r.metrics['chirp']
    above = [c for c in cycles if c['frequency'] > 0.25]
    assert above and all(c['gain'] < 1.0 for c in above)
    assert cycles[-1]['gain'] < min(c['gain'] for c in cycles if c['frequency'] <= 0.25)
    assert all(c['phase_deg'] < -30.0 for c in above)
    assert r.metrics['contact_losses'] == 0


# ---------------------------------------------------------------- the command
def cached(runs):
    # The command's own simulation is the study's (run_experiment on the same files): the
    # tests of what it writes take the session's runs instead of simulating them again.
    return lambda experiment, jobs, progress: list(runs(experiment.id).values())


def test_experiments_command_writes_report_and_plots(tmp_path, capsys, monkeypatch, runs):
    from hydro_force_control.tools import experiments as tool
    monkeypatch.setattr(tool, 'run_experiment', cached(runs))
    assert main(['E0', 'E1', '--out', str(tmp_path)]) == 0
    report = (tmp_path / 'report.md').read_text()
    assert '## E0' in report and '## E1' in report and '| rubber |' in report
    for exp_id in ('E0', 'E1'):
        png = tmp_path / f'{exp_id}.png'
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png.stat().st_size > 10000
    assert '| steel |' in capsys.readouterr().out
    # Two experiments are no study: no scorecard and no named results.
    assert not (tmp_path / 'scorecard.md').exists() and not (tmp_path / 'results.json').exists()


def test_halving_the_plant_step_changes_the_e1_force_trace_by_under_1pct_of_the_step(runs):
    # Issue 3 numerics: step refinement on the closed-loop E1 scenario (rubber and steel).
    for env in ('rubber', 'steel'):
        coarse = runs('E1')[env]
        s = coarse.scenario
        fine_plant = replace(s.plant, internal_step=s.plant.internal_step / 2.0)
        fine = simulate(replace(s, plant=fine_plant))
        rms = float(np.sqrt(np.mean((fine.f - coarse.trace.f) ** 2)))
        assert rms < 0.01 * 500.0, (env, rms)


# ---------------------------------------------------------------- the scorecard
# The paper's claims that the shipped preset does not meet, and why (docs/scorecard.md, "Known
# differences", gives the numbers). Each is a strict xfail: a change that makes it hold shows up
# as XPASS and fails, so this list and the docs have to follow (the test below: it is the
# committed results' list of failing claims).
KNOWN_DIFFERENCES = {
    'E1(c)': 'the loop is well damped at B_x = 1e4 (E2(c) needs it): the steps settle faster',
    'E3(c)': 'at 0.6 s the first impact leaves a bias on the first 200 N plateau',
    'E3(f)': 'at 1.2 s the force creeps down after the first impact instead of oscillating',
    'E3(h)': 'the stabilizer at 0.3 s settles the 500 N steps slower than B_x = 5e4',
    'E4(b)': 'with T_d = 0.6 s the tracking error grows with T^_d from 0.3 s on',
    'E5(b)': 'the stabilizer at 0.6 s tracks with a gain below 0.8 up to 0.2 Hz',
}


def test_the_known_differences_are_the_committed_failing_claims():
    # No run needed: the committed results (docs/results/experiments.json) name them.
    assert list(KNOWN_DIFFERENCES) == results.load('experiments')['claims_failing']


@pytest.mark.parametrize('claim_id', [
    pytest.param(c, marks=pytest.mark.xfail(strict=True, reason=KNOWN_DIFFERENCES[c]))
    if c in KNOWN_DIFFERENCES else c for c in claim_ids()])
def test_paper_claim(scorecard, claim_id):
    r = scorecard[claim_id]
    assert r.holds, f'{claim_id} ({r.claim.reading}): measured {r.reading.measured}'


def test_experiments_all_writes_the_scorecard_and_the_results_beside_the_report(
        tmp_path, capsys, monkeypatch, runs, study):
    # The runs are the session's; the plots are test_experiment_plots.py's and the test above's
    # (drawing all six takes a minute): here the command writes the report, the scorecard and
    # the named results from the runs.
    from hydro_force_control.tools import experiments as tool
    monkeypatch.setattr(tool, 'run_experiment', cached(runs))
    plotted = []
    monkeypatch.setattr(tool, 'plot_experiment',
                        lambda experiment, ran, path: plotted.append(path.name))
    assert main(['all', '--out', str(tmp_path)]) == 0
    assert plotted == [f'{e}.png' for e in ('E0', 'E1', 'E2', 'E3', 'E4', 'E5')]
    text = (tmp_path / 'scorecard.md').read_text()
    held = sum(r.holds for r in study.claims)
    assert f'{held} of {len(study.claims)} claims hold' in text
    assert '[scorecard.md](scorecard.md)' in (tmp_path / 'report.md').read_text()
    assert f'scorecard: {held} of {len(study.claims)} claims hold' in capsys.readouterr().out
    data = json.loads((tmp_path / 'results.json').read_text())
    assert data == results.to_data('experiments', summary(study))
    assert data['command'] == 'experiments all'
    # On the ideal preset it is the study experiments_ideal (the runs here are paper_lab's:
    # only the name is under test).
    assert main(['all', '--preset', 'ideal', '--out', str(tmp_path / 'ideal')]) == 0
    ideal = json.loads((tmp_path / 'ideal' / 'results.json').read_text())
    assert ideal['study'] == 'experiments_ideal'
    assert '`ideal`' in (tmp_path / 'ideal' / 'scorecard.md').read_text()
