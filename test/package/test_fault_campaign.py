"""The fault campaign's table names real tests, and its report renders every category."""

import ast
from pathlib import Path

from fault_campaign import CAMPAIGN, case_of, render

TEST_ROOT = Path(__file__).resolve().parents[1]


def _test_ids():
    ids = []
    for path in sorted(TEST_ROOT.rglob('test_*.py')):
        rel = path.relative_to(TEST_ROOT).as_posix()
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.FunctionDef) and node.name.startswith('test_'):
                ids.append(f'{rel}::{node.name}')
    return ids


def test_every_campaign_prefix_matches_a_test():
    ids = _test_ids()
    missing = [p for _, _, prefixes in CAMPAIGN for p in prefixes
               if not any(i.startswith(p) for i in ids)]
    assert not missing, f'campaign rows naming no test: {missing}'


def test_every_category_has_cases_and_the_table_counts_them():
    ids = _test_ids()
    for category, _, _ in CAMPAIGN:
        assert any((case_of('test/' + i) or ('',))[0] == category for i in ids), category
    results = {'test/' + i: 'passed' for i in ids if case_of('test/' + i)}
    some = next(iter(results))
    results[some] = 'failed'
    table = render(results)
    assert table.count('\n') == len(CAMPAIGN) + 1
    assert some.split('::')[-1] in table
