"""
Study results as data: each study's named numbers, with units, as JSON.

Every study (E0-E5 with the scorecard, on ``paper_lab`` and on ``ideal``; the comparison; the
first-contact study; the identification goals; ``tune``; the calibration) has a ``summary``
function that turns the study's result into ``{name: Value}``. Its command writes them as
``results.json`` beside its report, and ``make docs`` writes them to
``docs/results/<study>.json``, which the repository commits. The docs quote those files through
markers (``study.markers``), so a documented number is a key and a format, and the prose around
it lives in the markdown.

:data:`STUDIES` is the one list of studies: what each one runs (with the defaults of the command
it stands for) and where its summary is. :func:`run_study` runs a study at most once per
process, so the slow tests and ``make docs-check`` (one pytest session) never run one twice.
"""

from dataclasses import dataclass, field
import functools
import importlib
import json
import math
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: Where the committed results live (one ``<study>.json`` each).
RESULTS_DIR = ROOT / 'docs' / 'results'
#: Significant digits kept of a float: enough for every documented format, and stable against
#: last-bit differences between machines.
DIGITS = 6


@dataclass(frozen=True)
class Value:
    """
    One named result of a study.

    ``value``: a number, a string, a bool, None (a quantity that does not exist, such as the
    settling time of a plateau that never settles, or NaN), or a list/dict of those (a table's
    rows); ``unit``: its SI unit (``'N'``, ``'s'``, ``'%'``, ``''`` for a count or a ratio);
    ``what``: one line saying what it is.
    """

    value: object
    unit: str = ''
    what: str = ''


@dataclass(frozen=True)
class Study:
    """
    A study the docs quote.

    ``command``: the command line it stands for (with the defaults ``run`` uses);
    ``module``: the module with ``run`` and ``summary``; ``run``: name of the function
    ``run(jobs, **kwargs)`` that computes the study's result; ``summary``: name of the function
    ``summary(result) -> {name: Value}``; ``kwargs``: fixed arguments of ``run``.
    """

    command: str
    module: str
    run: str = 'doc_run'
    summary: str = 'summary'
    kwargs: dict = field(default_factory=dict)

    def functions(self):
        """Return ``(run, summary)``, imported."""
        mod = importlib.import_module(self.module)
        return getattr(mod, self.run), getattr(mod, self.summary)


_S = 'hydro_force_control.study.'
#: name -> the study. The name is the file name in docs/results/ and the first part of a key.
STUDIES = {
    'experiments': Study('experiments all', _S + 'experiments'),
    'experiments_ideal': Study('experiments all --preset ideal', _S + 'experiments',
                               kwargs={'preset': 'ideal'}),
    'compare': Study('experiments compare', _S + 'compare'),
    'first_contact': Study('experiments first-contact', _S + 'first_contact'),
    'identify': Study('experiments identify-goals --plants 20 --seed 0', _S + 'identify'),
    'tune': Study('tune --deadtime 0.03 / 0.1 / 0.3 / 0.6', _S + 'tuning'),
    'calibration': Study('experiments calibrate --minutes 40 and --sweep flow_gain=0.15,...,0.8 '
                         '(the committed logs), and 8 runs of E1-E3 rerun', _S + 'calibrate'),
}


def clean(value):
    """
    Return ``value`` as JSON data.

    Floats to :data:`DIGITS` significant digits, NaN and infinities as None, numpy scalars and
    arrays as Python numbers and lists, tuples as lists.
    """
    if isinstance(value, Value):
        raise TypeError('clean() takes the value of a Value, not the Value')
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if hasattr(value, 'tolist'):          # numpy scalar or array
        return clean(value.tolist())
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            return None
        return float(f'{value:.{DIGITS}g}')
    raise TypeError(f'{type(value).__name__} {value!r} is no JSON value')


def to_data(name, values):
    """Return the JSON document of study ``name``'s ``{key: Value}``."""
    if name not in STUDIES:
        raise ValueError(f'unknown study {name!r}; known: {", ".join(STUDIES)}')
    out = {}
    for key, v in values.items():
        if not isinstance(v, Value):
            raise TypeError(f'{name}.{key}: summary values must be Value, got {type(v).__name__}')
        if not key or not all(c.isalnum() or c == '_' for c in key) or key != key.lower():
            raise ValueError(f'{name}.{key}: a key is lower case letters, digits and _')
        entry = {'value': clean(v.value), 'unit': v.unit}
        if v.what:
            entry['what'] = v.what
        out[key] = entry
    return {'study': name, 'command': STUDIES[name].command, 'values': out}


def dumps(data):
    """Return ``data`` as the committed JSON text (sorted keys, one entry a line, newline)."""
    return json.dumps(data, indent=1, sort_keys=True, allow_nan=False) + '\n'


def write(path, name, values):
    """Write study ``name``'s ``values`` ({key: Value}) to ``path`` as JSON; return the data."""
    data = to_data(name, values)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(dumps(data))
    return data


def path_of(name, root=None):
    """Return the committed results file of study ``name``."""
    base = RESULTS_DIR if root is None else Path(root) / 'docs' / 'results'
    return base / f'{name}.json'


def load(name, root=None):
    """
    Return the committed ``{key: value}`` of study ``name`` (the values only, no units).

    Raises ``ValueError`` with the file's name when it is missing or malformed.
    """
    return {k: e['value'] for k, e in load_data(name, root)['values'].items()}


def load_data(name, root=None):
    """Return the whole committed JSON document of study ``name`` (checked)."""
    path = path_of(name, root)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f'{path}: missing (run `make docs` to compute study {name})') from None
    except json.JSONDecodeError as e:
        raise ValueError(f'{path}: not JSON ({e})') from None
    if not isinstance(data, dict) or data.get('study') != name or \
            not isinstance(data.get('values'), dict) or \
            not all(isinstance(e, dict) and 'value' in e and 'unit' in e
                    for e in data['values'].values()):
        raise ValueError(f'{path}: not the results of study {name} '
                         '({"study": ..., "values": {key: {"value": ..., "unit": ...}}})')
    return data


def run_study(name, jobs=2):
    """Run study ``name`` once per process (cached) and return its raw result."""
    # One cache key per (name, jobs) however the call spells them: functools.cache keys
    # run_study('x') and run_study('x', 2) apart, which would run a study twice.
    return _run_study(name, int(jobs))


@functools.cache
def _run_study(name, jobs):
    study = STUDIES[name]
    run, _ = study.functions()
    return run(jobs, **study.kwargs)


def fresh_data(name, jobs=2):
    """Return the JSON document study ``name`` computes now (cached per process)."""
    return _fresh_data(name, int(jobs))


@functools.cache
def _fresh_data(name, jobs):
    _, summary = STUDIES[name].functions()
    return to_data(name, summary(run_study(name, jobs)))


def differences(committed, fresh):
    """Return ``[(key, committed_entry, fresh_entry), ...]`` where the two documents differ."""
    a, b = committed['values'], fresh['values']
    return [(k, a.get(k), b.get(k)) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
