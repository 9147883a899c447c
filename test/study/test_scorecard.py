"""The scorecard's readings on synthetic runs whose answers are known, and its documents."""

import math
from pathlib import Path
import re

from hydro_force_control.sim.simulation import Trace, TRACE_FIELDS
from hydro_force_control.study.experiments import (EXPERIMENT_IDS, experiment_path,
                                                   load_experiment, RunResult)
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


@pytest.fixture(scope='module')
def perfect():
    out = {}
    for exp_id in EXPERIMENT_IDS:
        experiment = load_experiment(experiment_path(exp_id))
        out[exp_id] = [perfect_run(label, s) for label, s in experiment.runs]
    return {r.claim.id: r for r in score(out)}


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
    results = list(perfect.values())
    path = write_scorecard(tmp_path, results, preset='ideal')
    text = path.read_text()
    held, total, _ = summary(results)
    assert f'{held} of {total} claims hold' in text and '`ideal`' in text
    for claim_id in claim_ids():
        assert f'| {claim_id} |' in text
    assert scorecard_table(results).count('\n') == total + 1


def failing_in_docs():
    text = (ROOT / 'docs' / 'experiments' / 'scorecard.md').read_text()
    return re.findall(r'^\| (E\d\([a-z]\)) \|.*\| \*\*no\*\* \|$', text, re.M)


def test_readme_known_differences_list_every_claim_the_shipped_scorecard_fails():
    readme = (ROOT / 'README.md').read_text()
    start = readme.index('### Known differences from the paper')
    section = readme[start:readme.index('\n## ', start)]
    missing = [c for c in failing_in_docs() if f'**{c}**' not in section]
    assert not missing, f'README known differences omit {missing}'


def test_readme_scorecard_table_is_the_shipped_scorecard():
    # The README shows the table of docs/experiments/scorecard.md (claim, reading, measured,
    # holds); both come from the same `experiments all` run.
    def rows(text, columns):
        out = {}
        for line in text.splitlines():
            line = re.sub(r'<!-- /?fig(:[a-z0-9_]+)? -->', '', line)   # study.figures markers
            if re.match(r'^\| E\d\([a-z]\) \|', line):
                cells = [c.strip() for c in re.split(r'(?<!\\)\|', line.strip().strip('|'))]
                if len(cells) == columns:
                    out[cells[0]] = (cells[-3], cells[-2], cells[-1])
        return out
    docs = rows((ROOT / 'docs' / 'experiments' / 'scorecard.md').read_text(), 5)
    readme = rows((ROOT / 'README.md').read_text(), 4)
    assert set(docs) == set(claim_ids())
    assert readme == docs
