"""The shared text builders: one markdown table layout, choices in words."""

from pathlib import Path
import re

from hydro_force_control.text import markdown_table, one_of
import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_markdown_table_layout():
    assert markdown_table(['a', 'b'], [[1, 'x'], ('', 2.5)]) == (
        '| a | b |\n|---|---|\n| 1 | x |\n|  | 2.5 |')
    assert markdown_table(['a'], []) == '| a |\n|---|'


def test_a_bar_inside_a_cell_is_escaped_so_the_row_keeps_its_columns():
    table = markdown_table(['controller', '|bias| max (N)'], [['pi', 'a|b']])
    assert table.splitlines()[0] == r'| controller | \|bias\| max (N) |'
    assert table.splitlines()[2] == r'| pi | a\|b |'


def test_markdown_table_alignment_and_bad_shapes():
    assert markdown_table(('l', 'r', 'c', 'd'), [], align=('left', 'right', 'center', None)) \
        .splitlines()[1] == '|:---|---:|:---:|---|'
    with pytest.raises(ValueError, match='row .* has 1 cells for 2 columns'):
        markdown_table(('a', 'b'), [('x',)])
    with pytest.raises(ValueError, match='align has 1 entries for 2 columns'):
        markdown_table(('a', 'b'), [], align=('left',))
    with pytest.raises(ValueError, match="got 'middle'"):
        markdown_table(('a',), [], align=('middle',))


def test_one_of_words_a_choice():
    assert one_of([]) == '' and one_of(['a']) == 'a'
    assert one_of(('paper_lab', 'ideal')) == 'paper_lab or ideal'
    assert one_of({'free': 0, 'rubber': 0, 'steel': 0}, quote=True) == \
        "'free', 'rubber' or 'steel'"


def test_no_module_writes_a_markdown_table_by_hand():
    # A table rule or a hand-joined row anywhere but text.py is a second table builder.
    pattern = re.compile(r"""['"]\|-|' \| '\.join""")
    sources = [p for d in ('hydro_force_control', 'bench') for p in (ROOT / d).rglob('*.py')]
    offenders = [str(p.relative_to(ROOT)) for p in sources
                 if p.name != 'text.py' and pattern.search(p.read_text())]
    assert sources and offenders == []
