"""
``make docs-check``: the committed ``docs/results/*.json`` are what the studies compute now.

Each study runs once for the whole session (``results.run_study`` caches it), with the
defaults of the command it stands for, and its summary must equal the committed file key for
key (floats to the six significant digits the files keep). A difference names the keys; the
fix is ``make docs`` (or ``python -m hydro_force_control.tools.docs --study NAME``), and a
documented number that changes then shows in the diff of the markdown.
"""

from hydro_force_control.study import results
import pytest

pytestmark = pytest.mark.docs


@pytest.mark.parametrize('name', list(results.STUDIES))
def test_committed_results_equal_a_fresh_run(name):
    committed = results.load_data(name)
    fresh = results.fresh_data(name)
    diff = results.differences(committed, fresh)
    assert not diff, (f'docs/results/{name}.json is stale ({results.STUDIES[name].command}); '
                      'run `python -m hydro_force_control.tools.docs --study ' + name + '`:\n'
                      + '\n'.join(f'  {k}: committed {a!r}, now {b!r}' for k, a, b in diff[:40]))
