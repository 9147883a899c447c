"""
The documented figures (``study.figures``): markers, registry and the text against the studies.

The fast tests check the markers of README.md and docs/*.md against the registry (no orphan
either way, well formed) and the rewriting; the slow test runs every study once (what ``make
docs`` runs) and asserts that the text says what the studies compute.
"""

from hydro_force_control.study import compare, figures, identify
from hydro_force_control.tools import docs
import pytest

TEXTS = {rel: (figures.ROOT / rel).read_text() for rel in figures.doc_files()}


@pytest.mark.parametrize('rel', sorted(TEXTS))
def test_the_markers_of_every_page_are_well_formed(rel):
    assert figures.marker_errors(TEXTS[rel]) == []


def test_every_marker_names_a_registered_figure():
    used = figures.used_names()
    unknown = {name: files for name, files in used.items() if name not in figures.FIGURES}
    assert unknown == {}


def test_every_registered_figure_appears_in_the_text():
    used = figures.used_names()
    assert [name for name in figures.FIGURES if name not in used] == []


def test_every_figure_comes_from_a_known_study():
    assert {f.study for f in figures.FIGURES.values()} <= set(figures.STUDIES)
    assert {f.study for f in figures.FIGURES.values()} == set(figures.STUDIES)


def test_the_generated_blocks_of_the_study_commands_hold_their_figure():
    # The commands' own --doc writers put the same marker around their block as make docs.
    assert compare.DOC_FIGURE in figures.FIGURES and identify.DOC_FIGURE in figures.FIGURES
    assert f'<!-- fig:{compare.DOC_FIGURE} -->' in TEXTS['docs/comparison.md']
    assert f'<!-- fig:{identify.DOC_FIGURE} -->' in TEXTS['docs/identify.md']


@pytest.mark.parametrize('text, problem', [
    ('a <!-- fig:x -->1', 'has no'),
    ('a 1<!-- /fig -->', 'without an opening'),
    ('<!-- fig:Bad-Name -->1<!-- /fig -->', 'malformed'),
    ('<!-- fig:a -->1 <!-- fig:b -->2<!-- /fig --><!-- /fig -->', 'contains another'),
    ('<!-- fig:a --> 1<!-- /fig -->', 'space'),
])
def test_malformed_markers_are_named(text, problem):
    errors = figures.marker_errors(text)
    assert errors and problem in errors[0]


def test_rewrite_replaces_only_the_named_values_and_keeps_the_markers():
    text = ('gain <!-- fig:a -->1.33<!-- /fig --> at 0.4 Hz, '
            '<!-- fig:b -->| x |\n|---|<!-- /fig --> and <!-- fig:c -->7<!-- /fig -->')
    new = figures.rewrite(text, {'a': '1.45', 'b': '| y |\n|---|\n| 2 |'})
    assert new == ('gain <!-- fig:a -->1.45<!-- /fig --> at 0.4 Hz, '
                   '<!-- fig:b -->| y |\n|---|\n| 2 |<!-- /fig --> and '
                   '<!-- fig:c -->7<!-- /fig -->')
    assert figures.markers(new) == [('a', '1.45'), ('b', '| y |\n|---|\n| 2 |'), ('c', '7')]


def test_docs_check_reports_a_stale_figure_and_rewrites_it(tmp_path, monkeypatch):
    # A copy of the tree's pages: --check names the figure that differs, the rewrite fixes it.
    (tmp_path / 'docs').mkdir()
    for rel, text in TEXTS.items():
        (tmp_path / rel).write_text(text)
    monkeypatch.setattr(docs, 'ROOT', tmp_path)
    values = {name: value for rel in TEXTS for name, value in figures.markers(TEXTS[rel])}
    values['ideal_e5b_gain_0p4'] = '9.99'
    stale, errors = docs.figures(True, 1, values=values)
    assert errors == [] and len(stale) == 1 and 'fig:ideal_e5b_gain_0p4' in stale[0]
    assert "'9.99'" in stale[0]
    docs.figures(False, 1, values=values)
    assert 'fig:ideal_e5b_gain_0p4 -->9.99<!-- /fig -->' in (tmp_path / 'README.md').read_text()
    assert docs.figures(True, 1, values=values) == ([], [])


def test_docs_refuses_an_orphan_marker_with_one_line(tmp_path, monkeypatch, capsys):
    (tmp_path / 'docs').mkdir()
    for rel, text in TEXTS.items():
        (tmp_path / rel).write_text(text)
    (tmp_path / 'docs' / 'extra.md').write_text('x <!-- fig:no_such_figure -->1<!-- /fig -->\n')
    monkeypatch.setattr(docs, 'ROOT', tmp_path)
    stale, errors = docs.figures(True, 1, values={})
    assert stale == [] and errors == ['docs/extra.md: fig:no_such_figure is no registered figure']


def test_docs_tables_mode_is_current_and_fast():
    # The parameter and topic tables alone (what other tools and CI check), no study runs.
    assert docs.main(['--check', '--tables']) == 0


def test_the_calibration_figures_say_what_the_committed_search_log_gives():
    # The calibration study only reads docs/experiments/calibration/ (seconds), so it is fast.
    names = [n for n, f in figures.FIGURES.items() if f.study == 'calibration']
    values = figures.render(names, figures.STUDIES['calibration'].run(1))
    stale = figures.differences(values)
    assert stale == [], 'run `make docs`; stale figures:\n' + '\n'.join(
        f'{rel} fig:{name}: text {old!r}, computed {new!r}' for rel, name, old, new in stale)
    assert values['cal_search'].startswith('111 candidates')


# ---------------------------------------------------------------- slow: text against studies
_RESULTS = {}


def _study_values(study):
    if study not in _RESULTS:
        names = [n for n, f in figures.FIGURES.items() if f.study == study]
        _RESULTS[study] = figures.render(names, figures.STUDIES[study].run(2))
    return _RESULTS[study]


@pytest.mark.slow
@pytest.mark.parametrize('study', list(figures.STUDIES))
def test_the_text_says_what_the_study_computes(study):
    values = _study_values(study)
    stale = figures.differences(values)
    assert stale == [], 'run `make docs`; stale figures:\n' + '\n'.join(
        f'{rel} fig:{name}: text {old!r}, computed {new!r}' for rel, name, old, new in stale)
