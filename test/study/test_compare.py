"""The controller comparison: the set of runs, the score, the report, the CLI (quick set)."""

import math

from hydro_force_control.sim.plant import PlantParams
from hydro_force_control.study import compare
from hydro_force_control.tools.experiments import main as experiments_main
import pytest

ALL_CONTROLLERS = ('paper (36)', 'paper (13)', 'paper (36) + guard + estimation',
                   'proxy large B_x', 'smith', 'admittance', 'pi')


def test_every_registered_algorithm_takes_part(monkeypatch):
    from hydro_force_control import algorithms
    entry = algorithms.ALGORITHMS['pi']
    monkeypatch.setitem(algorithms.ALGORITHMS, 'pi_copy', entry)
    config = compare.load_config(quick=True)
    labels = [c['label'] for c in config['controllers']]
    assert labels == list(ALL_CONTROLLERS) + ['pi_copy']
    assert {c.controller for c in compare.build_cases(config)} == {*ALL_CONTROLLERS, 'pi_copy'}


@pytest.fixture(scope='module')
def quick_run(tmp_path_factory):
    """Run ``experiments compare --quick`` once with a doc to update; yield (out, doc, rc)."""
    out = tmp_path_factory.mktemp('compare')
    doc = out / 'comparison.md'
    doc.write_text(f'# Conclusions\n\nprose\n\n{compare.DOC_BEGIN}\nold\n{compare.DOC_END}\n'
                   'more prose\n')
    rc = experiments_main(['compare', '--quick', '--out', str(out), '--jobs', '2',
                           '--doc', str(doc)])
    yield out, doc, rc


def test_full_set_is_every_controller_on_every_case():
    cases = compare.build_cases(compare.load_config())
    # 3 E3 cases + 2 sweeps x 2 environments x 5 ratios + 1 chirp, per controller.
    assert len(cases) == len(ALL_CONTROLLERS) * (3 + 2 * 2 * 5 + 1)
    assert len({c.key for c in cases}) == len(cases)
    assert {c.controller for c in cases} == set(ALL_CONTROLLERS)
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


def test_quick_compare_writes_report_tables_plots_and_csv(quick_run):
    out, _, rc = quick_run
    assert rc == 0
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
    assert 'is best in' in report and 'Cases won:' in report
    for group in compare.GROUPS:
        png = out / f'compare_{group}.png'
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
        assert f'](compare_{group}.png)' in report
    rows = (out / 'metrics.csv').read_text().splitlines()
    assert rows[0].startswith('group,case,ratio,controller,settling_time_max')
    assert len(rows) == 1 + len(ALL_CONTROLLERS) * (1 + 2 + 2 + 1)


def test_quick_compare_rewrites_only_the_generated_block_of_the_doc(quick_run):
    _, doc, _ = quick_run
    text = doc.read_text()
    assert text.startswith('# Conclusions\n\nprose\n\n')
    assert text.endswith(f'{compare.DOC_END}\nmore prose\n')
    assert 'old' not in text and 'is best in' in text


def test_the_stabilizer_keeps_contact_where_eq_13_bounces(quick_run):
    # The paper's central claim (Sec. 5.5, E3): at T_d = 0.3 s, B_x = 1e4, (13) alone makes the
    # rod bounce off the block and (36) does not. A robust relation, not a calibrated number.
    out, _, _ = quick_run
    rows = {}
    for line in (out / 'metrics.csv').read_text().splitlines()[1:]:
        group, case, _, ctrl, *values = line.split(',')
        if group == 'E3' and case == 'rubber T_d=0.3':
            rows[ctrl] = dict(zip(('settle', 'overshoot', 'rms', 'bias', 'osc', 'losses'),
                                  map(float, values[:6])))
    assert rows['paper (36)']['losses'] == 0 < rows['paper (13)']['losses']
    assert rows['paper (36)']['osc'] < 0.5 * rows['paper (13)']['osc']


def test_update_doc_needs_the_markers(tmp_path):
    path = tmp_path / 'x.md'
    path.write_text('no markers\n')
    with pytest.raises(ValueError, match='no generated block'):
        compare.update_doc(path, {})


def test_bad_command_lines_exit_2(tmp_path, capsys):
    assert compare.main(['--jobs', '0', '--out', str(tmp_path)]) == 2
    assert compare.main(['--quick', '--controllers', 'lqr', '--out', str(tmp_path)]) == 2
    assert 'unknown controllers' in capsys.readouterr().err


def test_the_comparison_doc_has_the_markers_the_command_rewrites():
    from pathlib import Path
    text = (Path(__file__).resolve().parents[2] / 'docs' / 'comparison.md').read_text()
    assert compare.DOC_BEGIN in text and compare.DOC_END in text
