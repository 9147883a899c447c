"""One place selects matplotlib's headless backend for every plot of the package."""

from pathlib import Path

from hydro_force_control.plotting import pyplot

ROOT = Path(__file__).resolve().parents[2]


def test_pyplot_is_matplotlib_on_agg():
    import matplotlib
    plt = pyplot()
    assert plt.__name__ == 'matplotlib.pyplot'
    assert matplotlib.get_backend().lower() == 'agg'


def test_no_other_module_selects_a_backend():
    sources = [p for d in ('hydro_force_control', 'bench', 'launch') for p in
               (ROOT / d).rglob('*.py')]
    offenders = [str(p.relative_to(ROOT)) for p in sources
                 if p.name != 'plotting.py' and 'matplotlib.use(' in p.read_text()]
    assert sources and offenders == []
