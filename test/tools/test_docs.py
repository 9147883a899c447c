"""
The generated text of README.md and docs/*.md equals what the committed files give (fast).

Every marker (``study.markers``) is well formed, names a known value or block, and holds the
text its value gives under its format; the committed ``docs/results/*.json`` are the results of
known studies. Whether those files are still what the studies compute is ``make docs-check``
(``test/docs/``).
"""

import json

from hydro_force_control.study import markers, results
from hydro_force_control.tools import docs
import pytest

FILES = docs.doc_files()


@pytest.mark.parametrize('rel', FILES)
def test_markers_are_well_formed(rel):
    assert markers.errors((docs.ROOT / rel).read_text()) == []


@pytest.mark.parametrize('rel', FILES)
def test_every_marker_holds_the_text_of_the_committed_results(rel):
    texts = docs.Texts()
    wrong = []
    for m in markers.parse((docs.ROOT / rel).read_text()):
        want = texts(m)
        if (want.strip('\n') if m.is_block else want) != m.text.strip('\n'):
            wrong.append(f'line {m.line} {m.key}: {m.text[:80]!r} should be {want[:80]!r}')
    assert not wrong, 'stale (run `make docs`):\n' + '\n'.join(wrong)


def test_every_committed_results_file_is_a_known_studys():
    names = {p.stem for p in results.RESULTS_DIR.glob('*.json')}
    assert names - set(results.STUDIES) <= {'faults'}
    for name in names:
        data = results.load_data(name)
        assert data['study'] == name
        assert json.loads(results.dumps(data)) == data


def test_the_benchmark_and_code_tables_are_blocks_in_the_docs():
    # Every benchmark table of the docs is rendered from bench/results.json, and the
    # parameter, topic and campaign tables from their declarations.
    from bench.results import TABLES
    used = {m.key for rel in FILES for m in markers.parse((docs.ROOT / rel).read_text())}
    assert set(TABLES) | {'params', 'topics', 'campaign'} <= used


# ---------------------------------------------------------------- the format words
@pytest.mark.parametrize('value,words,text', [
    (13.46, ('.0f',), '13'),
    (0.0312, ('.1f',), '0.0'),
    (3, ('d',), '3'),
    (3.0, ('d',), '3'),
    (190000.0, ('sci',), '1.9e5'),
    (17400.0, ('sci2',), '1.74e4'),
    ([0.13, 0.42], ('.2f', 'range'), '0.13-0.42'),
    ([0.131, 0.134], ('.2f', 'range'), '0.13'),
    ([145.2, 15.0, 86.4], ('.0f',), '145, 15, 86'),
    (None, ('.2f', 'none=never'), 'never'),
    (None, ('.2f', 'none=does_not_settle'), 'does not settle'),
    ([None, 1.0, 2.0], ('.1f', 'range'), '1.0-2.0'),
    ('Smith', (), 'Smith'),
])
def test_format_value(value, words, text):
    assert markers.format_value(value, words) == text


@pytest.mark.parametrize('value,words,message', [
    (None, ('.2f',), 'none=WORD'),
    ('Smith', ('.0f',), 'takes no format'),
    (1.0, ('range',), 'range needs a list'),
    (1.0, ('.0f', '.1f'), 'two formats'),
    (1.0, ('%%x',), 'neither'),
    (True, (), 'bool'),
    ([[1, 2]], (), 'block'),
])
def test_a_bad_format_is_an_error_not_a_guess(value, words, message):
    with pytest.raises(ValueError, match=message):
        markers.format_value(value, words)


def test_errors_name_each_kind_of_bad_marker():
    text = ('a <!-- gen s.x .0f -->1<!-- /gen --> b <!-- /gen --> c <!-- gen s.y .0f --> 2'
            '<!-- /gen --> d <!-- fig:old -->3<!-- /fig --> <!-- gen tbl -->x<!-- /gen -->'
            ' <!-- gen s.z .0f .1f -->4<!-- /gen --> <!-- gen s.w %%q -->5<!-- /gen -->')
    found = '\n'.join(markers.errors(text))
    assert 'without an opening marker' in found
    assert 'starts or ends with a space' in found
    assert 'old syntax' in found
    assert 'own line' in found
    assert 'two formats' in found
    assert "format '%%q' is neither" in found
    assert markers.errors('x <!-- gen s.x .0f -->1<!-- /gen --> y') == []


def test_rewrite_replaces_values_and_blocks_and_keeps_the_rest():
    text = 'v <!-- gen s.a .1f -->old<!-- /gen --> w\n<!-- gen tbl -->\nold\n<!-- /gen -->\nz'

    def resolve(m):
        return 'T' if m.is_block else markers.format_value(2.25, m.spec)
    new = markers.rewrite(text, resolve)
    assert new == 'v <!-- gen s.a .1f -->2.2<!-- /gen --> w\n<!-- gen tbl -->\nT\n<!-- /gen -->\nz'


@pytest.fixture
def one_page(tmp_path, monkeypatch):
    # A checkout of one README and the results of one study (tune.x = 1.25 s), no blocks.
    def make(readme):
        (tmp_path / 'docs' / 'results').mkdir(parents=True)
        (tmp_path / 'README.md').write_text(readme)
        results.write(tmp_path / 'docs' / 'results' / 'tune.json', 'tune',
                      {'x': results.Value(1.25, 's')})
        monkeypatch.setattr(docs, 'ROOT', tmp_path)
        monkeypatch.setattr(docs, 'blocks', dict)
        return tmp_path
    return make


def test_check_lists_a_stale_marker_and_writes_nothing(one_page):
    tmp_path = one_page('a <!-- gen tune.x .1f -->9.9<!-- /gen --> b\n')
    assert docs.main(['--check']) == 1
    assert '9.9' in (tmp_path / 'README.md').read_text()
    assert docs.main(['--tables']) == 0
    assert (tmp_path / 'README.md').read_text() == 'a <!-- gen tune.x .1f -->1.2<!-- /gen --> b\n'
    assert docs.main(['--check']) == 0


def test_an_unknown_key_is_an_error(one_page):
    one_page('a <!-- gen tune.nope .1f -->9.9<!-- /gen --> b\n')
    assert docs.main(['--check']) == 2


# ---------------------------------------------------------------- the results files
def test_results_round_floats_and_write_nan_as_null(tmp_path):
    import math
    data = results.write(tmp_path / 'r.json', 'tune', {
        'a': results.Value(1 / 3, 's'), 'b': results.Value(math.nan, 's'),
        'c': results.Value([1.0, math.inf], 'N')})
    assert data['values']['a'] == {'value': 0.333333, 'unit': 's'}
    assert data['values']['b']['value'] is None
    assert data['values']['c']['value'] == [1.0, None]
    assert json.loads((tmp_path / 'r.json').read_text()) == data


@pytest.mark.parametrize('values,message', [
    ({'a': 1.0}, 'must be Value'),
    ({'Bad-Key': results.Value(1.0)}, 'lower case'),
    ({'a': results.Value(object())}, 'no JSON value'),
])
def test_results_refuse_what_is_not_a_named_value(values, message, tmp_path):
    with pytest.raises((TypeError, ValueError), match=message):
        results.write(tmp_path / 'r.json', 'tune', values)


def test_a_malformed_results_file_is_one_clear_error(tmp_path):
    (tmp_path / 'docs' / 'results').mkdir(parents=True)
    path = tmp_path / 'docs' / 'results' / 'tune.json'
    path.write_text('{"study": "tune"')
    with pytest.raises(ValueError, match='not JSON'):
        results.load('tune', tmp_path)
    path.write_text('{"study": "compare", "values": {}}')
    with pytest.raises(ValueError, match='not the results of study tune'):
        results.load('tune', tmp_path)
    path.unlink()
    with pytest.raises(ValueError, match='missing'):
        results.load('tune', tmp_path)


def test_run_study_runs_a_study_once_however_it_is_called(monkeypatch):
    # run_study('x') and run_study('x', 2) must share one run (the slow tests and docs-check
    # call it both ways in one session).
    calls = []
    monkeypatch.setitem(results.STUDIES, 'tune', results.Study(
        'tune', 'hydro_force_control.study.tuning'))
    results._run_study.cache_clear()
    import hydro_force_control.study.tuning as tuning
    monkeypatch.setattr(tuning, 'doc_run', lambda jobs: calls.append(jobs) or {'n': len(calls)})
    try:
        assert results.run_study('tune') is results.run_study('tune', 2)
        assert results.run_study('tune', jobs=2) is results.run_study('tune')
        assert calls == [2]
    finally:
        results._run_study.cache_clear()
