"""ament_pep257 on the package's docstrings."""

from pathlib import Path

from ament_pep257.main import main
import pytest

ROOT = Path(__file__).resolve().parents[2]
SOURCES = ['hydro_force_control', 'test', 'bench', 'launch', 'setup.py']


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    paths = [str(ROOT / s) for s in SOURCES if (ROOT / s).exists()]
    rc = main(argv=paths)
    assert rc == 0, 'Found code style errors / warnings'
