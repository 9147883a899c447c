"""
``bench/results.json``: well-formed, complete for the docs' tables, and rendered as recorded.

The file is what the last ``make bench`` measured; these tests check its form (every figure a
value, a floor or the reason there is none, a goal or none, a load), never its numbers.
"""

import json
import math

from bench import report, results
import pytest


def test_the_committed_results_file_is_well_formed():
    data = results.load()
    assert data['sections'], 'bench/results.json has no sections: run `make bench`'
    assert results.problems(data) == []


def _measuring():
    # `make bench BENCH=suite` times this suite: while it runs, the suite section it is
    # measuring cannot be in the file yet (bench_suite sets this for its child runs).
    import os
    return {'suite'} if os.environ.get('HFC_BENCH_SUITE') == '1' else set()


def test_every_figure_the_docs_name_is_in_the_results_file():
    data = results.load()
    known = results.figures(data)
    for name in results.TABLES:
        ids = results.table_ids(name, data)
        assert ids, name
        missing = [i for i in ids if i not in known and i.split('.')[0] not in _measuring()]
        assert missing == [], name


def test_every_section_of_the_bench_is_in_the_results_file():
    # One full `python -m bench` run: every module has its section.
    from pathlib import Path
    modules = {p.stem[len('bench_'):] for p in Path(results.__file__).parent.glob('bench_*.py')}
    assert set(results.load()['sections']) | _measuring() == modules


def _figure(**changes):
    report.take_figures()
    report.figure('core.x', 'x', {'p50': 1.0, 'p99': 2.0, 'n': 10}, ' us',
                  {'p50': 0.5, 'p99': 1.0, 'n': 10}, ('p99 < 3 us', lambda v: v < 3.0),
                  load=0.5, floor_label='bare')
    record = report.take_figures()[0]
    record.update(changes)
    return {'version': results.VERSION,
            'sections': {'core': results.section_record([record], (0.5, 0.4, 0.3),
                                                        (0.6, 0.4, 0.3))}}


def test_a_figure_records_its_ratio_verdict_and_load(capsys):
    data = _figure()
    fig = data['sections']['core']['figures'][0]
    assert fig['ratio'] == 2.0 and fig['met'] is True and fig['load'] == 0.5
    assert 'ratio 2.00' in capsys.readouterr().out
    assert results.problems(data) == []
    json.dumps(data, allow_nan=False)


@pytest.mark.parametrize('changes,problem', [
    ({'floor': None, 'floor_reason': None}, 'neither a floor nor the reason'),
    ({'load': None}, 'no load average'),
    ({'value': 'fast'}, 'is not a number'),
    ({'goal': None, 'met': True}, 'a verdict without a goal'),
    ({'id': 'ros.x'}, 'not in section core'),
])
def test_a_malformed_figure_is_named(changes, problem):
    found = results.problems(_figure(**changes))
    assert len(found) == 1 and problem in found[0]


def test_a_figure_needs_a_floor_or_the_reason_there_is_none():
    with pytest.raises(ValueError, match='floor'):
        report.figure('core.y', 'y', 1.0, ' s', load=0.1)
    report.take_figures()


def test_a_missing_number_is_null_in_the_file():
    report.take_figures()
    report.figure('core.z', 'z', math.nan, ' s', floor_reason='none here', load=0.1)
    record = report.take_figures()[0]
    assert record['value'] is None and record['ratio'] is None


def test_render_shows_each_figure_and_names_a_missing_one(tmp_path, monkeypatch):
    path = tmp_path / 'results.json'
    path.write_text(json.dumps(_figure()))
    monkeypatch.setitem(results.TABLES, 'test', ('core.x', 'ros.absent'))
    text = results.render('test', path)
    rows = [line for line in text.splitlines() if line.startswith('| ')][1:]
    assert rows[0].split(' | ')[1:5] == ['p50 1.00 / p99 2.00 us (n = 10)',
                                         'bare: p50 0.500 / p99 1.00 us (n = 10)', '2.00',
                                         'p99 < 3 us: met']
    assert 'not in bench/results.json: run `make bench BENCH=ros`' in rows[1]


def test_update_replaces_only_the_section_it_ran(tmp_path):
    path = tmp_path / 'results.json'
    results.update('core', {'figures': ['a']}, path)
    results.update('ros', {'figures': ['b']}, path)
    results.update('core', {'figures': ['c']}, path)
    assert results.load(path)['sections'] == {'core': {'figures': ['c']},
                                              'ros': {'figures': ['b']}}
