"""The generated blocks of the README and docs/ equal their renderers' output."""

from hydro_force_control.tools import docs
import pytest


@pytest.mark.parametrize('rel,name,render', docs.SECTIONS,
                         ids=[f'{rel}:{name}' for rel, name, _ in docs.SECTIONS])
def test_every_generated_section_equals_its_rendering(rel, name, render):
    text = (docs.ROOT / rel).read_text()
    assert docs.section(text, name) == render().strip(), (
        f'{rel} ({name}) is stale: run `make docs` (python -m hydro_force_control.tools.docs)')


def test_the_benchmark_tables_are_generated_sections():
    # Every benchmark table of the docs is rendered from bench/results.json.
    from bench.results import TABLES
    generated = {(rel, name) for rel, name, _ in docs.SECTIONS}
    assert {('README.md', 'bench'), ('docs/ros.md', 'bench-ros'),
            ('docs/ros.md', 'bench-lockstep'), ('docs/bags.md', 'bench-bag')} <= generated
    assert set(TABLES) == {name for _, name, _ in docs.SECTIONS if name.startswith('bench')}


def test_check_reports_a_stale_block(tmp_path, monkeypatch):
    # --check names a block that differs from its rendering and writes nothing.
    (tmp_path / 'doc.md').write_text('a\n<!-- t:start -->\nold\n<!-- t:end -->\nb\n')
    monkeypatch.setattr(docs, 'ROOT', tmp_path)
    monkeypatch.setattr(docs, 'SECTIONS', (('doc.md', 't', lambda: 'new'),))
    assert docs.main(['--check', '--tables']) == 1
    assert 'old' in (tmp_path / 'doc.md').read_text()
    assert docs.main(['--tables']) == 0
    assert docs.section((tmp_path / 'doc.md').read_text(), 't') == 'new'
