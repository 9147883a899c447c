"""
Every figure README.md and docs/*.md quote from a study, in one registry.

In the text each figure sits between a marker pair that GitHub does not render::

    E5(b) resonates (gain <!-- fig:ideal_e5b_gain_0p4 -->1.45<!-- /fig --> at 0.4 Hz)

(a table or a sentence may span lines between the same pair). :data:`FIGURES` maps each NAME to
the study it comes from (:data:`STUDIES`, each the function the study's command runs, with the
command's defaults) and a function of that study's result that formats it. Nothing is cached:
:func:`compute` runs every study a set of figures needs once (``python -m
hydro_force_control.tools.docs`` runs all of them, a few minutes on two cores) and
:func:`rewrite` puts the values into the text. Benchmark figures, parameter defaults, the
paper's values and thresholds declared in code are not figures of this registry: they are
inputs, not results.
"""

from dataclasses import dataclass
import math
from pathlib import Path
import re
import statistics
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

#: ``<!-- fig:NAME -->VALUE<!-- /fig -->``; NAME is lower case, digits and ``_``.
OPEN = '<!-- fig:'
CLOSE = '<!-- /fig -->'
MARKER = re.compile(r'<!-- fig:([a-z0-9_]+) -->(.*?)<!-- /fig -->', re.S)
_OPENER = re.compile(r'<!-- fig:([^ >]*) -->')


def doc_files(root=ROOT):
    """Return README.md and the markdown pages directly under docs/ (relative paths)."""
    root = Path(root)
    return ['README.md'] + sorted(f'docs/{p.name}' for p in (root / 'docs').glob('*.md'))


# ---------------------------------------------------------------- studies
def _experiments(jobs, preset=None):
    from hydro_force_control.study.experiments import (EXPERIMENT_IDS, experiment_path,
                                                       load_experiment, run_experiment,
                                                       with_plant_preset)
    from hydro_force_control.study.scorecard import score
    ran = {}
    for exp_id in EXPERIMENT_IDS:
        experiment = load_experiment(experiment_path(exp_id))
        if preset is not None:
            experiment = with_plant_preset(experiment, preset)
        ran[exp_id] = run_experiment(experiment, jobs=jobs)
    return Experiments(ran, score(ran))


def _compare(jobs):
    from hydro_force_control.study import compare
    return compare.run_cases(compare.build_cases(compare.load_config()), jobs=jobs)


def _first_contact(jobs):
    from hydro_force_control.study import first_contact
    config = first_contact.load_config()
    results = first_contact.run_cases(first_contact.build_cases(config), config, jobs=jobs)
    return results, config


def _identify(jobs):
    from hydro_force_control.study import identify
    return identify.evaluate_random_plants(20, 0, jobs=jobs)


def _tune(jobs):
    from hydro_force_control import analysis
    rig = analysis.PAPER_RIG
    plant = {k: rig[k] for k in ('M', 'B', 'M_x', 'K_r', 'W_0')}
    # tune's default table (B_x 1e4-2e5, T = 0.01 s) as tune computes it, and the recommendations
    b_xs = (1e4, 5e4, 1e5, 2e5)
    return {'plant': plant, 'recommend': {
        td: analysis.recommend(td, 45.0, **plant) for td in (0.03, 0.1, 0.3, 0.6)},
        'table': {b_x: {'cond': analysis.stability_condition(B_x=b_x, **plant),
                        'eigenvalues': analysis.eigenvalues(B_x=b_x, **plant),
                        'delay_margin': analysis.delay_margin(B_x=b_x, **plant),
                        'd_max': analysis.max_stable_delay_samples(T=0.01, B_x=b_x, **plant)}
                  for b_x in b_xs}}


CALIBRATION = ROOT / 'docs' / 'experiments' / 'calibration'


def _calibration(jobs):
    # The committed output of the 40-minute search and of the flow-gain sweep, read back with
    # calibrate's own readers (seconds): rerunning the search is the command's job, not docs'.
    from hydro_force_control.study import calibrate
    settings = calibrate.Settings()
    report = (CALIBRATION / 'calibration.md').read_text()
    wall = re.search(r'([0-9.]+) min of wall time', report)
    if wall is None:
        raise ValueError(f'{CALIBRATION / "calibration.md"}: no "min of wall time" in the header')
    return {'settings': settings,
            'records': calibrate.read_log(CALIBRATION / 'search.jsonl', settings),
            'wall_minutes': float(wall.group(1)),
            'sweep': calibrate.read_sweep(CALIBRATION / 'sweep-flow_gain.jsonl')}


def _calibration_runs(jobs):
    # E1-E3 on `paper_lab` and E1/E3 at the sweep's flow gain 0.5 (seconds): the valve openings
    # and first impacts the calibration section quotes, which the sweep's log does not hold.
    from hydro_force_control.study import calibrate
    settings = calibrate.Settings()
    return {'paper_lab': calibrate.run_candidate(settings, {}, ('E1', 'E2', 'E3'), jobs=jobs),
            'flow_gain_0p5': calibrate.run_candidate(settings, {'flow_gain': 0.5},
                                                     ('E1', 'E3'), jobs=jobs)}


@dataclass(frozen=True)
class Study:
    """A study the figures come from: the command it stands for and ``run(jobs)``."""

    command: str
    run: Callable


#: name -> the study; ``run(jobs)`` is what the command computes (no file is written).
STUDIES = {
    'experiments': Study('experiments all', lambda jobs: _experiments(jobs)),
    'experiments_ideal': Study('experiments all --preset ideal',
                               lambda jobs: _experiments(jobs, 'ideal')),
    'compare': Study('experiments compare', _compare),
    'first_contact': Study('experiments first-contact', _first_contact),
    'identify': Study('python -m hydro_force_control.study.identify --plants 20 --seed 0',
                      _identify),
    'tune': Study('tune --deadtime 0.03 / 0.1 / 0.3 / 0.6', _tune),
    'calibration': Study('experiments calibrate --minutes 40 (+ --sweep flow_gain=...): '
                         'its committed log in docs/experiments/calibration/', _calibration),
    'calibration_runs': Study('experiments calibrate --sweep flow_gain=0.3,0.5 (E1-E3 only)',
                              _calibration_runs),
}


class Experiments:
    """The runs of E0-E5 by experiment id and label, and the scorecard's claim results."""

    def __init__(self, ran, claims):
        """Keep ``ran`` (id -> RunResult list) and ``claims`` (ClaimResult list)."""
        from hydro_force_control.study.scorecard import Runs
        self.ran = ran
        self.runs = Runs(ran)
        self.claims = {c.claim.id: c for c in claims}
        self.claim_list = list(claims)

    def metrics(self, exp_id, label):
        """Return the metrics of run ``label`` of experiment ``exp_id``."""
        for run in self.ran[exp_id]:
            if run.label == label:
                return run.metrics
        raise KeyError(f'{exp_id} has no run {label!r}')


# ---------------------------------------------------------------- registry
@dataclass(frozen=True)
class Figure:
    """A documented figure: the study it comes from and ``render(result) -> str``."""

    study: str
    render: Callable


FIGURES = {}


def figure(name, study):
    """Register the decorated ``render(result)`` as figure ``name`` of ``study``."""
    if study not in STUDIES:
        raise ValueError(f'figure {name!r}: unknown study {study!r}')

    def register(render):
        if name in FIGURES:
            raise ValueError(f'figure {name!r} is registered twice')
        if not re.fullmatch(r'[a-z0-9_]+', name):
            raise ValueError(f'figure name {name!r}: use a-z, 0-9 and _')
        FIGURES[name] = Figure(study, render)
        return render
    return register


# ---------------------------------------------------------------- formatting helpers
def num(value, fmt='{:.0f}', nan='never'):
    """Format ``value`` with ``fmt``; NaN (e.g. a plateau that never settles) as ``nan``."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return nan
    return fmt.format(value)


def span(values, fmt='{:.0f}', sep='-'):
    """Return ``lo-hi`` of ``values`` formatted (one value if they format alike)."""
    values = [v for v in values if not math.isnan(v)]
    lo, hi = fmt.format(min(values)), fmt.format(max(values))
    return lo if lo == hi else f'{lo}{sep}{hi}'


def sci(value, digits=2):
    """Return ``value`` as ``1.9e6`` (``digits`` after the point, no ``+`` or leading zero)."""
    mantissa, exponent = f'{value:.{digits}e}'.split('e')
    return f'{mantissa}e{int(exponent)}'


def median(values):
    """Return the median of ``values``."""
    return statistics.median(values)


# ---------------------------------------------------------------- text
def marker_errors(text):
    """Return the problems of the figure markers in ``text`` (empty when well formed)."""
    errors = []
    pos = 0
    while True:
        i = text.find('<!-- fig', pos)
        j = text.find('<!-- /fig', pos)
        if i < 0 and j < 0:
            break
        if j >= 0 and (i < 0 or j < i):
            line = text.count('\n', 0, j) + 1
            errors.append(f'line {line}: {CLOSE} without an opening marker')
            pos = j + len(CLOSE)
            continue
        line = text.count('\n', 0, i) + 1
        m = _OPENER.match(text, i)
        if not m or not re.fullmatch(r'[a-z0-9_]+', m.group(1)):
            errors.append(f'line {line}: malformed opening marker '
                          f'{text[i:text.find("-->", i) + 3]!r}')
            pos = i + 1
            continue
        end = text.find(CLOSE, m.end())
        nxt = text.find('<!-- fig', m.end())
        if end < 0:
            errors.append(f'line {line}: fig:{m.group(1)} has no {CLOSE}')
            pos = m.end()
            continue
        if 0 <= nxt < end:
            errors.append(f'line {line}: fig:{m.group(1)} contains another marker')
        if text[end - 1:end] == '\n' or text[m.end():m.end() + 1] == ' ':
            errors.append(f'line {line}: fig:{m.group(1)} value starts or ends with a space '
                          'or a newline')
        pos = end + len(CLOSE)
    return errors


def markers(text):
    """Return ``[(name, value), ...]`` of the figure markers in ``text``, in order."""
    return [(m.group(1), m.group(2)) for m in MARKER.finditer(text)]


def rewrite(text, values):
    """Return ``text`` with every marker whose name is in ``values`` holding that value."""
    def put(m):
        name = m.group(1)
        if name not in values:
            return m.group(0)
        return f'{OPEN}{name} -->{values[name]}{CLOSE}'
    return MARKER.sub(put, text)


def used_names(root=ROOT):
    """Return ``{name: [file, ...]}`` of the markers in :func:`doc_files`."""
    used = {}
    for rel in doc_files(root):
        for name, _ in markers((Path(root) / rel).read_text()):
            used.setdefault(name, []).append(rel)
    return used


def compute(names=None, jobs=2, progress=None):
    """
    Run each study the figures ``names`` (default: all) need once; return ``{name: value}``.

    ``progress(study_name)`` is called before each study runs.
    """
    names = list(FIGURES) if names is None else list(names)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ValueError(f'unknown figure {unknown[0]!r}')
    values = {}
    for study in STUDIES:
        wanted = [n for n in names if FIGURES[n].study == study]
        if not wanted:
            continue
        if progress:
            progress(study)
        result = STUDIES[study].run(jobs)
        values.update(render(wanted, result))
    return values


def render(names, result):
    """Return ``{name: value}`` of the figures ``names`` from their study's ``result``."""
    values = {}
    for name in names:
        value = str(FIGURES[name].render(result))
        if value != value.strip() or not value:
            raise ValueError(f'figure {name!r} renders {value!r}: empty, or space at an end')
        values[name] = value
    return values


def differences(values, root=ROOT):
    """Return ``[(file, name, text_value, computed_value), ...]`` where the text differs."""
    out = []
    for rel in doc_files(root):
        for name, old in markers((Path(root) / rel).read_text()):
            if name in values and values[name] != old:
                out.append((rel, name, old, values[name]))
    return out


# ================================================================ the figures
# ---------------------------------------------------------------- E0-E5 on paper_lab
def _sc():
    from hydro_force_control.study import scorecard
    return scorecard


def _plateau(r, exp_id, label, i, key):
    return r.metrics(exp_id, label)['plateaus'][i][key]


def _big_settling(r, exp_id, label):
    return _sc()._settling_times(r.runs, exp_id, label)


def _chirp_at(r, label, freq):
    cycles = r.metrics('E5', label)['chirp']
    return min(cycles, key=lambda c: abs(c['frequency'] - freq))


E5A = '(a) controller 13, no deadtime'
E5B = '(b) stabilizer, Td=0.6'


def _losses(n):
    """Return ``'1 contact loss'`` or ``'N contact losses'``."""
    return f"{n} contact loss{'' if n == 1 else 'es'}"


@figure('scorecard_held', 'experiments')
def _scorecard_held(r):
    held = sum(c.holds for c in r.claim_list)
    return f'{held} of {len(r.claim_list)}'


@figure('scorecard_table', 'experiments')
def _scorecard_table(r):
    from hydro_force_control.text import markdown_table
    rows = [(c.claim.id, c.claim.reading, c.reading.measured, 'yes' if c.holds else '**no**')
            for c in r.claim_list]
    return markdown_table(('claim', 'reading (tested)', 'measured on `paper_lab`', 'holds'), rows)


@figure('headline_e0', 'experiments')
def _headline_e0(r):
    d = [1e3 * r.metrics('E0', lab)['onset_delays'][0] for lab in ('u=-1', 'u=+1')]
    if f'{d[0]:.0f}' == f'{d[1]:.0f}':
        return f'{d[0]:.0f} ms both directions'
    return f'{d[0]:.0f} ms (u = -1), {d[1]:.0f} ms (u = +1)'


@figure('headline_e1', 'experiments')
def _headline_e1(r):
    sc = _sc()
    m = {env: r.metrics('E1', env) for env in ('rubber', 'steel')}
    swing = [sc._position_swing(r.runs, env) for env in m]
    return (f"settles in {num(m['rubber']['settling_time_max'], '{:.2f} s')} (rubber) / "
            f"{num(m['steel']['settling_time_max'], '{:.2f} s')} (steel), steady RMS "
            f"{span([x['steady_rms_max'] for x in m.values()], '{:.1f}')} N; swing "
            f'{swing[0]:.1f} / {swing[1]:.1f} mm')


def _e2(r, label):
    return r.metrics('E2', label)


@figure('headline_e2_0p3', 'experiments')
def _headline_e2_0p3(r):
    a, b, c = (_e2(r, f'Td=0.3 Bx={x}') for x in ('1e4', '5e4', '1e5'))
    return (f"1e4: {_losses(a['contact_losses'])}; 5e4 settles in "
            f"{num(b['settling_time_max'], '{:.2f} s')}, {b['overshoot_max_pct']:.0f} % "
            f"overshoot; 1e5 in {num(c['settling_time_max'], '{:.2f} s')}")


@figure('headline_e2_0p6', 'experiments')
def _headline_e2_0p6(r):
    parts = []
    for x in ('1e4', '5e4', '1e5'):
        m = _e2(r, f'Td=0.6 Bx={x}')
        parts.append(f"{x}: {_losses(m['contact_losses'])}, settles "
                     f"{num(m['settling_time_max'], 'in {:.2f} s')}, oscillation "
                     f"{m['oscillation_max']:.0f} N")
    return '; '.join(parts)


@figure('headline_e3_0p3', 'experiments')
def _headline_e3_0p3(r):
    a, b = r.metrics('E3', 'Td=0.3 no stabilizer'), r.metrics('E3', 'Td=0.3')
    return (f"{a['contact_losses']} / {b['contact_losses']} contact losses, steady RMS max "
            f"{b['steady_rms_max']:.0f} N with the stabilizer")


@figure('headline_e3_long', 'experiments')
def _headline_e3_long(r):
    m = {lab: r.metrics('E3', lab) for lab in ('Td=0.6', 'Td=1.2')}
    flips = {lab: _sc()._mean(s.flips for s in r.runs.big_steps('E3', lab)) for lab in m}
    return (f"{_losses(sum(x['contact_losses'] for x in m.values()))}; steady RMS max "
            f"{m['Td=0.6']['steady_rms_max']:.0f} N (0.6) and "
            f"{m['Td=1.2']['steady_rms_max']:.0f} N (1.2); band crossings per 500 N step "
            f"{flips['Td=0.6']:.1f} (0.6) and {flips['Td=1.2']:.1f} (1.2)")


@figure('headline_e4', 'experiments')
def _headline_e4(r):
    sc = _sc()
    errors = {e: sc._tracking_error(r.runs, 'E4', sc._e4_label(0.3, e))
              for e in sc.E4_ESTIMATES[0.3]}
    best = min(errors, key=errors.get)
    bias = [sc._low_plateau_bias(r.runs, 0.3, e) for e in (0.3, 0.4, 0.5, 0.6)]
    zero = r.metrics('E4', sc._e4_label(0.3, 0.0))
    return (f"T^_d = 0: {_losses(zero['contact_losses'])}, swing "
            f"{sc._swing(r.runs, 'E4', sc._e4_label(0.3, 0.0)):.0f} N; best at {best:g} s; "
            f'bias at 15-17 s {bias[0]:.0f} N (0.3) to {bias[-1]:.0f} N (0.6)')


@figure('headline_e5', 'experiments')
def _headline_e5(r):
    a = r.metrics('E5', E5A)['chirp']
    b = r.metrics('E5', E5B)
    last = _chirp_at(r, E5B, 0.4)
    return (f"(a) gain {span([c['gain'] for c in a], '{:.2f}')}, phase >= "
            f"{min(c['phase_deg'] for c in a):.0f} deg; (b) gain "
            f"{_chirp_at(r, E5B, 0.125)['gain']:.2f} -> {last['gain']:.2f}, phase "
            f"{last['phase_deg']:.0f} deg at 0.4 Hz, {_losses(b['contact_losses'])}")


@figure('e3_first_overshoot_0p3', 'experiments')
def _e3_first_overshoot_0p3(r):
    return f"{r.metrics('E3', 'Td=0.3')['first_overshoot_pct']:.0f}"


@figure('e3_first_overshoot_0p6', 'experiments')
def _e3_first_overshoot_0p6(r):
    return f"{r.metrics('E3', 'Td=0.6')['first_overshoot_pct']:.0f}"


@figure('e3_first_overshoot_1p2', 'experiments')
def _e3_first_overshoot_1p2(r):
    return f"{r.metrics('E3', 'Td=1.2')['first_overshoot_pct']:.0f}"


@figure('e3_0p6_bias_first', 'experiments')
def _e3_0p6_bias_first(r):
    return f"{_plateau(r, 'E3', 'Td=0.6', 0, 'steady_bias'):.0f}"


@figure('e3_0p6_bias_third', 'experiments')
def _e3_0p6_bias_third(r):
    return f"{_plateau(r, 'E3', 'Td=0.6', 2, 'steady_bias'):.0f}"


@figure('e3_0p6_rms_plateaus', 'experiments')
def _e3_0p6_rms_plateaus(r):
    return ', '.join(f"{p['steady_rms']:.0f}" for p in r.metrics('E3', 'Td=0.6')['plateaus'])


@figure('e3_1p2_bias_first', 'experiments')
def _e3_1p2_bias_first(r):
    return f"{_plateau(r, 'E3', 'Td=1.2', 0, 'steady_bias'):.0f}"


@figure('e3_1p2_bias_third', 'experiments')
def _e3_1p2_bias_third(r):
    return f"{_plateau(r, 'E3', 'Td=1.2', 2, 'steady_bias'):.0f}"


@figure('e3f_swings', 'experiments')
def _e3f_swings(r):
    s = {lab: _sc()._swing(r.runs, 'E3', lab) for lab in ('Td=0.3', 'Td=0.6', 'Td=1.2')}
    return f"{s['Td=1.2']:.0f} N against {s['Td=0.3']:.0f} N and {s['Td=0.6']:.0f} N"


@figure('e3f_crossings_1p2', 'experiments')
def _e3f_crossings_1p2(r):
    return f"{_sc()._mean(s.flips for s in r.runs.big_steps('E3', 'Td=1.2')):.1f}"


@figure('e1c_settling', 'experiments')
def _e1c_settling(r):
    return (f"{span(_big_settling(r, 'E1', 'rubber'), '{:.2f}')} s on rubber and "
            f"{span(_big_settling(r, 'E1', 'steel'), '{:.2f}')} s on steel")


@figure('e3h_settling', 'experiments')
def _e3h_settling(r):
    sc = _sc()
    stab = sc._mean_nan(_big_settling(r, 'E3', 'Td=0.3'))
    visc = sc._mean_nan(_big_settling(r, 'E2', 'Td=0.3 Bx=5e4'))
    down = _plateau(r, 'E3', 'Td=0.3', 2, 'settling_time')
    return (f'the 500 N steps settle in {num(stab, "{:.2f} s")} on average with the '
            f'stabilizer at 0.3 s, in {num(visc, "{:.2f} s")} with B_x = 5e4 (the step down '
            f'to 200 N takes the stabilizer {num(down, "{:.2f} s")})')


@figure('e4b_errors', 'experiments')
def _e4b_errors(r):
    sc = _sc()
    e = {x: sc._tracking_error(r.runs, 'E4', sc._e4_label(0.6, x)) for x in (0.3, 0.6, 0.9)}
    return f'{e[0.3]:.0f} N at 0.3 s to {e[0.6]:.0f} N at 0.6 s and {e[0.9]:.0f} N at 0.9 s'


@figure('e5b_gains', 'experiments')
def _e5b_gains(r):
    lo, mid = _chirp_at(r, E5B, 0.125), _chirp_at(r, E5B, 0.2)
    return (f"gain {lo['gain']:.2f} at 0.125 Hz and {mid['gain']:.2f} at 0.2 Hz (phase "
            f"{lo['phase_deg']:.0f} deg at 0.125 Hz)")


@figure('e5b_gain_0p4', 'experiments')
def _e5b_gain_0p4(r):
    return f"{_chirp_at(r, E5B, 0.4)['gain']:.2f}"


# ---------------------------------------------------------------- E0-E5 on ideal
@figure('ideal_e1_rubber', 'experiments_ideal')
def _ideal_e1_rubber(r):
    m = r.metrics('E1', 'rubber')
    return f"{m['oscillation_max']:.0f} N on rubber at {m['frequency']:.0f} Hz"


@figure('ideal_e1_steel_losses', 'experiments_ideal')
def _ideal_e1_steel_losses(r):
    return f"{r.metrics('E1', 'steel')['contact_losses']}"


@figure('ideal_e3_first_overshoot', 'experiments_ideal')
def _ideal_e3_first_overshoot(r):
    return f"{r.metrics('E3', 'Td=0.3')['first_overshoot_pct']:.0f}"


@figure('ideal_e3_steel_losses', 'experiments_ideal')
def _ideal_e3_steel_losses(r):
    return f"{r.metrics('E3', 'Td=0.6 steel')['contact_losses']}"


@figure('ideal_e5b_gain_0p4', 'experiments_ideal')
def _ideal_e5b_gain_0p4(r):
    return f"{_chirp_at(r, E5B, 0.4)['gain']:.2f}"


@figure('ideal_scorecard_held', 'experiments_ideal')
def _ideal_scorecard_held(r):
    return f'{sum(c.holds for c in r.claim_list)} of {len(r.claim_list)}'


# ---------------------------------------------------------------- identify (20 random plants)
def _worst(results, key):
    return max(abs(r[key]) for r in results)


@figure('identify_block', 'identify')
def _identify_block(results):
    from hydro_force_control.study import identify
    return identify.goal_block(results, plants=20, seed=0)


@figure('identify_errors', 'identify')
def _identify_errors(results):
    return ', '.join(f'{100 * _worst(results, k):.1f} %'
                     for k in ('deadtime_error', 'stiffness_error')) + \
        f' and {100 * _worst(results, "flow_error_max"):.1f} %'


@figure('identify_losses', 'identify')
def _identify_losses(results):
    n = sum(r['contact_losses'] for r in results)
    return 'never loses contact' if n == 0 else f'loses contact {n} times'


@figure('identify_within_goal', 'identify')
def _identify_within_goal(results):
    from hydro_force_control.study.identify import GOALS
    return str(sum(abs(r['steady_ratio']) <= GOALS['steady_ratio'] for r in results))


@figure('identify_worst_ratio', 'identify')
def _identify_worst_ratio(results):
    return f'{_worst(results, "steady_ratio"):.2f}'


@figure('identify_same_error', 'identify')
def _identify_same_error(results):
    return str(sum(f'{r["steady_ratio"]:.2f}' == '1.00' for r in results))


@figure('identify_worst_plant', 'identify')
def _identify_worst_plant(results):
    i = max(range(len(results)), key=lambda k: results[k]['steady_ratio'])
    r = results[i]
    return (f'Plant {i} misses the 1.2x goal** ({r["steady_ratio"]:.2f}: '
            f'{r["steady_rms"]:.1f} N against {r["steady_rms_true"]:.1f} N): the hardest corner '
            f'(flow gain {r["flow_gain"]:.2f}, `K_r` {sci(r["stiffness"], 1)} N/m, `T_d` '
            f'{r["deadtime_true"]:.2f} s, {r["friction"]:.0f} N of friction, '
            f'{100 * r["air_fraction"]:.1f} % air)')


@figure('identify_run', 'identify')
def _identify_run(results):
    relief = sum(r['run_relief'] for r in results)
    return (('no relief' if relief == 0 else f'a relief on {relief} plants')
            + ' and no end stop was reached, the largest contact force was '
            f'{max(r["run_max_contact_force"] for r in results):.0f} N, and the run took '
            f'{span([r["run_duration"] for r in results])} s')


@figure('identify_sheet', 'identify')
def _identify_sheet(results):
    over = [r['overshoot_sheet'] for r in results if r['overshoot_sheet'] >= 100.0]
    lost = [(i, r['contact_losses_sheet']) for i, r in enumerate(results)
            if r['contact_losses_sheet'] > 0]
    kept = [r['steady_rms_sheet'] for r in results if r['contact_losses_sheet'] == 0]
    losses = ' and '.join(str(n) for _, n in lost)
    plants = ' and '.join(str(i) for i, _ in lost)
    return (f'overshoots by {span(over)} % on {len(over)} of the {len(results)} plants, '
            f'loses contact on {len(lost)} ({losses} contact losses on plants {plants}), and '
            f'its steady RMS error is {span(kept)} N on the others')


# ---------------------------------------------------------------- tune (the paper's rig)
def _two_digits(x):
    text = f'{x:.2g}'
    return text if '.' in text or 'e' in text else f'{x:.1f}'


@figure('tune_recommend_table', 'tune')
def _tune_recommend_table(r):
    from hydro_force_control.text import markdown_table
    rows = [(f'{td:g} s', f'{sci(rec.B_x)} N s/m', f'{rec.crossover_frequency:.1f} rad/s',
             f'{_two_digits(rec.bandwidth / (2 * math.pi))} Hz')
            for td, rec in r['recommend'].items()]
    return markdown_table(('`T_d`', 'recommended `B_x` for 45 deg (rubber, `W_0` = 6.64e6)',
                           'crossover `w_c`', 'closed-loop bandwidth'), rows)


@figure('tune_recommend_short', 'tune')
def _tune_recommend_short(r):
    parts = [f'{sci(rec.B_x, 1)} ({td:g} s)' for td, rec in r['recommend'].items()]
    return ', '.join(parts[:-1]) + f', {parts[-1].replace(" (", " N s/m (")}'


# ---------------------------------------------------------------- compare (the comparison)
PAPER = 'paper (36)'
GUARD = 'paper (36) + guard + estimation'
BASELINES = ('proxy large B_x', 'smith', 'admittance', 'pi')


def _case(results, group, case, ratio=None):
    """Return ``{controller: metrics}`` of one case of the comparison."""
    return {c.controller: r.metrics for c, r in results.values()
            if (c.group, c.case, c.ratio) == (group, case, ratio)}


def _steps_cases(results):
    from hydro_force_control.study import compare
    return [cid for cid in compare._case_ids(results) if cid[0] != 'E5b']


def _best_baseline(runs):
    name = min(BASELINES, key=lambda c: (runs[c]['contact_losses'] > 0,
                                         runs[c]['steady_rms_max']))
    return name, runs[name]['steady_rms_max']


_NAMES = {'proxy large B_x': 'large `B_x`', 'smith': 'Smith', 'admittance': 'admittance',
          'pi': 'PI'}


@figure('compare_verdict', 'compare')
def _compare_verdict(results):
    from hydro_force_control.study import compare
    return '\n'.join(compare.verdict(results)[1])


@figure('cmp_plain_best', 'compare')
def _cmp_plain_best(results):
    from hydro_force_control.study import compare
    winners, _ = compare.verdict(results)
    plain = sum(1 for _, ranked in winners
                if [c for c, _ in ranked if c.controller in (PAPER,) + BASELINES][0].controller
                == PAPER)
    return f'{plain} of {len(winners)}'


@figure('cmp_paper_losses', 'compare')
def _cmp_paper_losses(results):
    n = sum(r.metrics['contact_losses'] for c, r in results.values() if c.controller == PAPER)
    return 'never loses contact' if n == 0 else f'loses contact {n} times'


@figure('cmp_eq13_losses_0p3', 'compare')
def _cmp_eq13_losses_0p3(results):
    return str(_case(results, 'E3', 'rubber T_d=0.3')['paper (13)']['contact_losses'])


@figure('cmp_rubber_0p3', 'compare')
def _cmp_rubber_0p3(results):
    runs = _case(results, 'E3', 'rubber T_d=0.3')
    name, value = _best_baseline(runs)
    return (f"{runs[PAPER]['steady_rms_max']:.0f} N on rubber against {value:.0f} N for the best "
            f'baseline ({_NAMES[name]})')


@figure('cmp_over_td', 'compare')
def _cmp_over_td(results):
    return f"{_case(results, 'deadtime_sweep', 'rubber', 1.5)[PAPER]['steady_rms_max']:.0f}"


@figure('cmp_over_kr', 'compare')
def _cmp_over_kr(results):
    return f"{_case(results, 'stiffness_sweep', 'rubber', 2.0)[PAPER]['steady_rms_max']:.0f}"


@figure('cmp_0p6', 'compare')
def _cmp_0p6(results):
    parts = []
    for env in ('steel', 'rubber'):
        runs = _case(results, 'E3', f'{env} T_d=0.6')
        name, value = _best_baseline(runs)
        paper = runs[PAPER]['steady_rms_max']
        verb = 'against' if value < paper else 'loses to (36) with'
        parts.append(f'{_NAMES[name]} on {env}: {value:.0f} N {verb} {paper:.0f} N')
    return '; '.join(parts)


@figure('cmp_halved', 'compare')
def _cmp_halved(results):
    parts = []
    for env in ('rubber', 'steel'):
        cases = [_case(results, g, env, 0.5) for g in ('deadtime_sweep', 'stiffness_sweep')]
        base = [_best_baseline(runs)[1] for runs in cases]
        paper = [runs[PAPER]['steady_rms_max'] for runs in cases]
        parts.append(f"{span(base, '{:.1f}')} N against {span(paper, '{:.1f}')} N on {env}")
    return ' and '.join(parts)


@figure('cmp_overshoot', 'compare')
def _cmp_overshoot(results):
    paper = _case(results, 'E3', 'rubber T_d=0.3')[PAPER]['first_overshoot_pct']
    others = [r.metrics['first_overshoot_pct'] for c, r in results.values()
              if c.controller in ('smith', 'proxy large B_x') and c.group != 'E5b']
    return f'{paper:.0f} % overshoot at 0.3 s against {span(others)} %'


def _guard_near(results):
    from hydro_force_control.study import compare
    winners, _ = compare.verdict(results)
    near, misses = compare.near_best(winners, GUARD)
    best = sum(1 for _, ranked in winners if ranked[0][0].controller == GUARD)
    return near, best, len(winners)


@figure('cmp_guard_near', 'compare')
def _cmp_guard_near(results):
    near, best, total = _guard_near(results)
    return f'{near} of {total} cases (best in {best})'


def _sweep_values(results, controller, env):
    return [_case(results, g, env, ratio)[controller]['steady_rms_max']
            for g, env_, ratio in [(c[0], c[1], c[2]) for c in _steps_cases(results)]
            if g != 'E3' and env_ == env]


@figure('cmp_guard_sweeps', 'compare')
def _cmp_guard_sweeps(results):
    return (f"{span(_sweep_values(results, GUARD, 'rubber'), '{:.1f}')} N on rubber and "
            f"{span(_sweep_values(results, GUARD, 'steel'), '{:.1f}')} N on steel")


@figure('cmp_guard_0p6', 'compare')
def _cmp_guard_0p6(results):
    v = [_case(results, 'E3', f'{env} T_d=0.6')[GUARD]['steady_rms_max']
         for env in ('rubber', 'steel')]
    return f'{v[0]:.1f} / {v[1]:.1f} N'


def _chirp_gain(metrics, freq):
    return min(metrics['chirp'], key=lambda c: abs(c['frequency'] - freq))['gain']


@figure('cmp_guard_chirp_0p25', 'compare')
def _cmp_guard_chirp_0p25(results):
    runs = _case(results, 'E5b', 'E5(b) chirp T_d=0.6')
    return f'{_chirp_gain(runs[GUARD], 0.25):.2f}'


@figure('cmp_guard_misses', 'compare')
def _cmp_guard_misses(results):
    from hydro_force_control.study import compare
    winners, _ = compare.verdict(results)
    missed = []
    for cid, ranked in winners:
        runs = {c.controller: r.metrics for c, r in ranked}
        near, _ = compare.near_best([(cid, ranked)], GUARD)
        if not near:
            missed.append((cid, runs[GUARD]['steady_rms_max'],
                           ranked[0][1].metrics['steady_rms_max']))
    if not missed:
        return 'it misses no case'
    names = ', '.join(compare._case_name(cid) for cid, _, _ in missed)
    return (f"it misses {len(missed)} ({names}: {span([m[1] for m in missed], '{:.1f}')} N "
            f"against {span([m[2] for m in missed], '{:.1f}')} N)")


# ---------------------------------------------------------------- first-contact study
def _fc(result, controller):
    results, _ = result
    return {c.case_id: r.metrics for c, r in results.values()
            if c.controller == controller and c.prior is None}


def _fc_prior(result, prior):
    results, _ = result
    return [(c, r.metrics) for c, r in results.values() if c.prior == prior]


def _g2(values, sep='-'):
    return span(values, '{:.2g}', sep)


@figure('first_contact_block', 'first_contact')
def _first_contact_block(result):
    from hydro_force_control.study import first_contact
    results, config = result
    return first_contact.summary_block(results, config, 'first_contact').strip()


@figure('fc_runs', 'first_contact')
def _fc_runs(result):
    return str(len(result[0]))


@figure('fc_table', 'first_contact')
def _fc_table(result):
    from hydro_force_control.text import markdown_table
    _, config = result
    ref, rec = _fc(result, config['reference']), _fc(result, config['recommended'])
    first = {cid: m['peak_ratio'] for cid, m in ref.items()}
    at = [first[(td, 'rubber', 200.0, 0.0002)] for td in (0.3, 1.2)]
    tds = sorted({cid[0] for cid in ref})

    def rms(runs):
        return ' / '.join(_g2([m['steady_rms'] for cid, m in runs.items() if cid[0] == td])
                          for td in tds)
    ratio = [rec[cid]['t_09'] / ref[cid]['t_09'] for cid in rec]
    td_err = [100 * m['td_error'] for m in rec.values()]
    rows = [
        ('first-impact peak / `f_d`',
         f"{span(first.values(), '{:.2f}')} ({at[0]:.2g} at 0.3 s, {at[1]:.2g} at 1.2 s on "
         'rubber, 200 N, 0.2 mm)',
         f"{span([m['peak_ratio'] for m in rec.values()], '{:.2f}')} in all {len(rec)} cases"),
        ('contact losses', str(sum(m['contact_losses'] for m in ref.values())),
         str(sum(m['contact_losses'] for m in rec.values()))),
        ('approach in the retreat branch of (36c)',
         f"{span([100 * m['retreat_share'] for m in ref.values()])} % of the samples",
         f"{span([100 * m['retreat_share'] for m in rec.values()])} %"),
        ('steady RMS error (last 5 s) at `T_d` ' + ' / '.join(f'{td:g}' for td in tds) + ' s',
         f'{rms(ref)} N', f'{rms(rec)} N'),
        ('time to 0.9 `f_d`', f"{_g2([m['t_09'] for m in ref.values()])} s",
         f'{_g2(ratio)}x longer (median {median(ratio):.2g}x)'),
        ('`K^_r` / `T^_d` at the end (true priors)', '',
         f"within {100 * max(abs(m['k_error']) for m in rec.values()):.2g} % / "
         f"{span(td_err, '{:+.0f}', ' to ').lstrip('+')} % of the total deadtime"),
    ]
    return markdown_table(('', 'eq. (36)', 'guard + estimation'), rows)


@figure('fc_baselines', 'first_contact')
def _fc_baselines(result):
    _, config = result
    rec = _fc(result, config['recommended'])
    smith, large = _fc(result, 'smith'), _fc(result, 'proxy large B_x')
    peak = max(m['peak_ratio'] for runs in (smith, large) for m in runs.values())
    later = [median([runs[cid]['t_09'] / rec[cid]['t_09'] for cid in runs])
             for runs in (smith, large)]
    return (f'at most {peak:.2f} `f_d`) but reach 0.9 `f_d` {later[0]:.2g}x / {later[1]:.2g}x '
            'later')


_PRIORS = (('stiffness', 0.25), ('stiffness', 4.0), ('deadtime', 0.5), ('deadtime', 2.0))


@figure('fc_prior_medians', 'first_contact')
def _fc_prior_medians(result):
    out = []
    for prior in _PRIORS:
        key = 'k_converged' if prior[0] == 'stiffness' else 'td_converged'
        times = [m[key] if math.isfinite(m[key]) else math.inf
                 for _, m in _fc_prior(result, prior)]
        out.append(f'{median(times):.2g}')
    return ' / '.join(out)


@figure('fc_prior_losses', 'first_contact')
def _fc_prior_losses(result):
    n = sum(m['contact_losses'] for prior in _PRIORS for _, m in _fc_prior(result, prior))
    return 'nothing loses contact' if n == 0 else _losses(n)


@figure('fc_soft_peak', 'first_contact')
def _fc_soft_peak(result):
    return f"{max(m['peak_ratio'] for _, m in _fc_prior(result, ('stiffness', 0.25))):.2g}"


@figure('fc_floor', 'first_contact')
def _fc_floor(result):
    from hydro_force_control.study import first_contact
    _, config = result
    ref, rec = _fc(result, config['reference']), _fc(result, config['recommended'])
    blocked = sum(1 for cid in rec if rec[cid]['floor_t09'] / ref[cid]['t_09']
                  > first_contact.T09_RATIO_LIMIT)
    over = [rec[cid]['t_09'] / rec[cid]['floor_t09'] for cid in rec]
    return (f'can be within 1.5x in {blocked} of the {len(rec)} cases (the floor '
            f'`T_tot (1.75 + gap K_r / (1.2 f_d))`), and the guard is {_g2(over)}x above that '
            'floor')


@figure('fc_slow_priors', 'first_contact')
def _fc_slow_priors(result):
    from hydro_force_control.study import first_contact
    k = [m['k_converged'] for _, m in _fc_prior(result, ('stiffness', 4.0))]
    k = [t if math.isfinite(t) else math.inf for t in k]
    td = [m['td_converged'] for _, m in _fc_prior(result, ('deadtime', 2.0))]
    td = [t if math.isfinite(t) else math.inf for t in td]
    k_slow = sum(t > first_contact.STIFFNESS_WITHIN for t in k)
    td_slow = sum(t > first_contact.DEADTIME_WITHIN for t in td)
    return (f'more than {first_contact.STIFFNESS_WITHIN:g} s after contact in {k_slow} of '
            f'{len(k)} runs (up to {max(k):.2g} s), from `T^_d` x2 the deadtime more than '
            f'{first_contact.DEADTIME_WITHIN:g} s in {td_slow} of {len(td)}')


@figure('fc_steady_priors', 'first_contact')
def _fc_steady_priors(result):
    from hydro_force_control.study import first_contact
    _, config = result
    rec = _fc(result, config['recommended'])
    runs = [(c, m) for prior in _PRIORS for c, m in _fc_prior(result, prior)]
    ratios = [(m['steady_rms'] / rec[c.case_id]['steady_rms'], m['steady_rms'],
               rec[c.case_id]['steady_rms']) for c, m in runs]
    over = sum(1 for r, _, _ in ratios if not r <= first_contact.STEADY_RATIO_LIMIT)
    r, mine, true = max(ratios, key=lambda x: x[0])
    return (f'{over} of {len(ratios)} runs with wrong priors exceed 1.5x the steady error with '
            f'the true ones (worst {r:.2g}x, {mine:.0f} N against {true:.0f} N)')


# ---------------------------------------------------------------- calibration (committed log)
def _held(record):
    return [i for i, v in record['claims'].items() if v[0]]


def _failed(record):
    return [i for i, v in record['claims'].items() if not v[0]]


def _cal_base(r):
    # generation 0 starts with the base preset itself, then the argued seeds (calibrate.SEEDS)
    return [x for x in r['records'] if x['generation'] == 0]


def _and(items):
    items = list(items)
    return ' and '.join(items) if len(items) < 3 else ', '.join(items[:-1]) + f' and {items[-1]}'


@figure('cal_search', 'calibration')
def _cal_search(r):
    records = r['records']
    complete = sum(1 for x in records if x['complete'])
    worker = sum(x['wall_time'] for x in records) / 60.0
    return (f'{len(records)} candidates, {complete} of them on every experiment and '
            f'{len(records) - complete} stopped early, in {r["wall_minutes"]:.0f} min of wall '
            f'time on two workers ({worker:.0f} min of worker time)')


@figure('cal_best_held', 'calibration')
def _cal_best_held(r):
    from hydro_force_control.study import calibrate
    best = calibrate.best_records(r['records'], 1)[0]
    base = _cal_base(r)[0]
    if best['held'] <= base['held']:
        return (f"none holds more than the {base['held']} of {base['total']} claims "
                '`paper_lab` held then')
    return (f"the best holds {best['held']} of {best['total']} claims against the "
            f"{base['held']} `paper_lab` held then")


#: how the README names the search's dimensions (label, factor to the unit, unit)
_CAL_LABELS = {'flow_gain': ('flow gain', 1.0, ''),
               'friction_smoothing_velocity': ('pre-sliding velocity', 1e3, ' mm/s'),
               'rubber.environment_damping': ("the rubber's damping", 1.0, ' N s/m'),
               'rubber.environment_stiffness': ("the rubber's stiffness", 1.0, ' N/m'),
               'coulomb_friction': ('Coulomb friction', 1.0, ' N'),
               'air_fraction': ('air', 100.0, ' %')}
#: a parameter of the best candidate further than this from the base is named
_CAL_NAMED = 0.1


def _cal_num(x):
    return f'{x:.2g}' if abs(x) < 100 else f'{x:.0f}'


@figure('cal_best_values', 'calibration')
def _cal_best_values(r):
    from hydro_force_control.study import calibrate
    settings = r['settings']
    best = calibrate.best_records(r['records'], 1)[0]['values']
    base = calibrate.base_values(settings)
    named, rest = [], 0.0
    for d in settings.space:
        # relative to the base value (to the range's top where the base is 0: an off branch)
        change = abs(best[d.name] - base[d.name]) / (abs(base[d.name]) or d.hi)
        if change <= _CAL_NAMED:
            rest = max(rest, change)
            continue
        label, factor, unit = _CAL_LABELS.get(d.name, (f'`{d.name}`', 1.0, ''))
        named.append(f'{label} {_cal_num(best[d.name] * factor)} instead of '
                     f'{_cal_num(base[d.name] * factor)}{unit}')
    return ', '.join(named) + f', the rest within {100 * rest:.0f} %'


@figure('cal_best_trade', 'calibration')
def _cal_best_trade(r):
    from hydro_force_control.study import calibrate
    best = calibrate.best_records(r['records'], 1)[0]
    base = _cal_base(r)[0]
    gained = [i for i in _held(best) if i in _failed(base)]
    lost = [i for i in _failed(best) if i in _held(base)]
    return f'trade {_and(gained) or "nothing"} for {_and(lost) or "nothing"}'


@figure('cal_seeds_held', 'calibration')
def _cal_seeds_held(r):
    # calibrate.SEEDS: a uniform flow gain, two notched spools, then the viscoelastic rubber
    seeds = _cal_base(r)[1:]
    return span([x['held'] for x in seeds[:3]])


@figure('cal_visco_held', 'calibration')
def _cal_visco_held(r):
    base, *seeds = _cal_base(r)
    visco = seeds[3]
    same = _failed(visco) == _failed(base)
    return f"{visco['held']}" + (f' (the same {_count(len(_failed(base)))} fail)' if same else
                                 f' (failing {_and(_failed(visco))})')


def _count(n):
    words = ('no', 'one', 'two', 'three', 'four', 'five', 'six', 'seven', 'eight', 'nine')
    return words[n] if n < len(words) else str(n)


@figure('cal_never_held', 'calibration')
def _cal_never_held(r):
    from hydro_force_control.study import calibrate
    return _and(c for c, share, _, _ in calibrate.tradeoffs(r['records']) if share == 0.0)


# the flow-gain sweep
def _sweep_claim(record, claim):
    holds, _, measured = record['claims'][claim]
    return holds, measured


def _e1c_rubber(record):
    # E1(c)'s reading: 'rubber 0.42, 0.41, 0.39 s; steel ...' (never: the step does not settle)
    text = _sweep_claim(record, 'E1(c)')[1].split(';')[0]
    return [math.nan if v.strip() == 'never' else float(v)
            for v in text.replace('rubber', '').replace(' s', '').split(',')]


def _first_holding(records, claim):
    return next((x['value'] for x in records if _sweep_claim(x, claim)[0]), None)


@figure('cal_sweep_table', 'calibration')
def _cal_sweep_table(r):
    from hydro_force_control.text import markdown_table
    records = r['sweep']
    most = max(x['held'] for x in records)

    def bold(text, yes):
        return f'**{text}**' if yes else text

    def e2c(x):
        holds, measured = _sweep_claim(x, 'E2(c)')
        m = re.search(r'settles in (\S+?)(?: s)?, overshoot (\d+) %', measured)
        settle = m.group(1) if m else '?'
        if holds:
            return f'yes ({settle} s, {m.group(2)} %)' if x['held'] == most else 'yes'
        first_no = x is next(y for y in records if y['value'] > best_value
                             and not _sweep_claim(y, 'E2(c)')[0])
        if first_no:
            tail = 'never settles' if settle == 'never' else f'settles in {settle} s'
            return f'no ({m.group(2)} %, {tail})'
        return 'no'

    best_value = next(x['value'] for x in records if x['held'] == most)
    e5b_first, e4b_first = (_first_holding(records, c) for c in ('E5(b)', 'E4(b)'))

    def e5b(x):
        gain = re.search(r'gain >= ([0-9.]+)', _sweep_claim(x, 'E5(b)')[1]).group(1)
        return bold(gain, x['value'] == e5b_first)

    def e4b(x):
        best = re.search(r'best T\^_d = ([0-9.]+) s', _sweep_claim(x, 'E4(b)')[1]).group(1)
        return bold(best, x['value'] == e4b_first)

    def e1ab(x):
        a, b = (_sweep_claim(x, c)[0] for c in ('E1(a)', 'E1(b)'))
        return 'yes' if a and b else ('no' if not (a or b) else
                                      ('steel: no' if a else 'rubber: no'))

    def e1c(x):
        values = _e1c_rubber(x)
        return 'never' if all(math.isnan(v) for v in values) else f"{span(values, '{:.2f}')} s"

    def yes(x, claim):
        return 'yes' if _sweep_claim(x, claim)[0] else 'no'

    rows = [('claims held',) + tuple(bold(x['held'], x['held'] == most) for x in records),
            ('E2(c): B_x = 5e4 good at 0.3 s',) + tuple(e2c(x) for x in records),
            ('E5(b): gain up to 0.2 Hz (>= 0.8)',) + tuple(e5b(x) for x in records),
            ('E4(b): best T^_d for T_d = 0.6 s',) + tuple(e4b(x) for x in records),
            ('E4(e): over-estimate leaves a bias',) + tuple(yes(x, 'E4(e)') for x in records),
            ('E1(a)/(b): converges',) + tuple(e1ab(x) for x in records),
            ('E1(c): rubber settling (0.5-1.0 s)',) + tuple(e1c(x) for x in records)]
    return markdown_table(('flow gain',) + tuple(f"{x['value']:g}" for x in records), rows)


@figure('cal_sweep_e2c_last', 'calibration')
def _cal_sweep_e2c_last(r):
    return f"{max(x['value'] for x in r['sweep'] if _sweep_claim(x, 'E2(c)')[0]):g}"


@figure('cal_sweep_e4b_first', 'calibration')
def _cal_sweep_e4b_first(r):
    return f"{_first_holding(r['sweep'], 'E4(b)'):g}"


@figure('cal_sweep_e5b_first', 'calibration')
def _cal_sweep_e5b_first(r):
    return f"{_first_holding(r['sweep'], 'E5(b)'):g}"


@figure('cal_sweep_e1c_span', 'calibration')
def _cal_sweep_e1c_span(r):
    return span([v for x in r['sweep'] for v in _e1c_rubber(x)], '{:.2f}')


@figure('cal_sweep_e1c_slowest', 'calibration')
def _cal_sweep_e1c_slowest(r):
    records = r['sweep']
    slowest = max(records, key=lambda x: max(v for v in _e1c_rubber(x) if not math.isnan(v))
                  if not all(math.isnan(v) for v in _e1c_rubber(x)) else -1.0)
    most = max(records, key=lambda x: x['held'])
    lost = [i for i in _failed(slowest) if i in _held(most)]
    worst = max(v for v in _e1c_rubber(slowest) if not math.isnan(v))
    return (f"{worst:.2f} s at a gain of {slowest['value']:g}) has already lost "
            f"{_and(lost)} (held at {most['value']:g}")


# ---------------------------------------------------------------- compare: docs/comparison.md
def _steel_0p3(results):
    # the comparison has no E3 steel case at 0.3 s: the deadtime sweep's exact estimate is it
    return _case(results, 'deadtime_sweep', 'steel', 1.0)


def _ranked_baselines(runs):
    return sorted(BASELINES, key=lambda c: (runs[c]['contact_losses'] > 0,
                                            runs[c]['steady_rms_max']))


@figure('cmp_paper_sweeps', 'compare')
def _cmp_paper_sweeps(results):
    values = _sweep_values(results, PAPER, 'rubber') + _sweep_values(results, PAPER, 'steel')
    return f'from {min(values):.1f} to {max(values):.0f} N'


@figure('cmp_guard_0p6_long', 'compare')
def _cmp_guard_0p6_long(results):
    runs = {env: _case(results, 'E3', f'{env} T_d=0.6') for env in ('rubber', 'steel')}
    best = {env: _best_baseline(r) for env, r in runs.items()}
    env = min(best, key=lambda e: best[e][1])
    guard = [runs[e][GUARD] for e in runs]
    paper = [runs[e][PAPER] for e in runs]
    return (f"{guard[0]['steady_rms_max']:.1f} N (rubber) and {guard[1]['steady_rms_max']:.1f} "
            f"N (steel) against {paper[0]['steady_rms_max']:.0f} N and "
            f"{paper[1]['steady_rms_max']:.0f} N for (36) and {best[env][1]:.0f} N for the best "
            f'baseline ({_NAMES[best[env][0]]} on {env}), with a first-impact overshoot of '
            f"{span([g['first_overshoot_pct'] for g in guard])} % instead of "
            f"{span([p['first_overshoot_pct'] for p in paper])} %")


def _chirp_runs(results):
    return _case(results, 'E5b', 'E5(b) chirp T_d=0.6')


_CHIRP_FREQS = (0.125, 0.25, 0.4)


@figure('cmp_guard_chirp', 'compare')
def _cmp_guard_chirp(results):
    runs = _chirp_runs(results)

    def gains(m):
        return ' / '.join(f'{_chirp_gain(m, x):.2f}' for x in _CHIRP_FREQS)
    return (f"{runs[GUARD]['tracking_rms']:.0f} N (Smith {runs['smith']['tracking_rms']:.0f} N, "
            f"(36) {runs[PAPER]['tracking_rms']:.0f} N) and its gain {gains(runs[GUARD])} at "
            f"{' / '.join(f'{x:g}' for x in _CHIRP_FREQS)} Hz ({gains(runs[PAPER])} for (36))")


@figure('cmp_eq13_losses_rest', 'compare')
def _cmp_eq13_losses_rest(results):
    at = [_case(results, 'E3', f'{env} T_d=0.6')['paper (13)']['contact_losses']
          for env in ('rubber', 'steel')]
    return (f"{span(at)} at 0.6 s, {_chirp_runs(results)['paper (13)']['contact_losses']} in "
            'the chirp')


@figure('cmp_paper_lost_cases', 'compare')
def _cmp_paper_lost_cases(results):
    runs = [r.metrics for c, r in results.values() if c.controller == PAPER]
    lost = sum(1 for m in runs if m['contact_losses'] > 0)
    return f"{'none' if lost == 0 else lost} of the {len(runs)} cases"


@figure('cmp_accuracy_0p3', 'compare')
def _cmp_accuracy_0p3(results):
    rubber, steel = _case(results, 'E3', 'rubber T_d=0.3'), _steel_0p3(results)
    r1, s1, s2 = _ranked_baselines(rubber)[0], *_ranked_baselines(steel)[:2]
    return (f"{rubber[PAPER]['steady_rms_max']:.1f} N steady RMS on rubber and "
            f"{steel[PAPER]['steady_rms_max']:.1f} N on steel. The best baseline gets "
            f"{rubber[r1]['steady_rms_max']:.0f} N ({_NAMES[r1]}) and "
            f"{steel[s1]['steady_rms_max']:.0f} N ({_NAMES[s1]}) / "
            f"{steel[s2]['steady_rms_max']:.0f} N ({_NAMES[s2]})")


@figure('cmp_settled_0p3', 'compare')
def _cmp_settled_0p3(results):
    runs = _case(results, 'E3', 'rubber T_d=0.3')
    settled = [c for c in ('paper (13)',) + BASELINES
               if not runs[c]['plateaus_settled'].startswith('0/')]
    n, total = runs[PAPER]['plateaus_settled'].split('/')
    lead = ("the only one of the paper's controllers and the baselines that settles any plateau"
            if not settled else f"not alone in settling plateaus ({', '.join(settled)} too)")
    return f'{lead} ({n} of {total} on rubber'


@figure('cmp_first_contact_0p3', 'compare')
def _cmp_first_contact_0p3(results):
    runs = _case(results, 'E3', 'rubber T_d=0.3')
    return (f"{runs[PAPER]['first_contact']:.2f} s after the start, "
            f"{span([runs[c]['first_contact'] for c in BASELINES], '{:.2g}')} s for the "
            'baselines')


def _over_cases(results):
    return [_case(results, 'deadtime_sweep', env, 1.5) for env in ('rubber', 'steel')] + \
        [_case(results, 'stiffness_sweep', env, 2.0) for env in ('rubber', 'steel')]


@figure('cmp_over_estimates', 'compare')
def _cmp_over_estimates(results):
    cases = _over_cases(results)
    p = [runs[PAPER]['steady_rms_max'] for runs in cases]
    best = all(runs[PAPER]['steady_rms_max'] < min(runs[c]['steady_rms_max'] for c in BASELINES)
               and runs[PAPER]['contact_losses'] == 0 for runs in cases)
    base = [runs[c]['steady_rms_max'] for runs in cases for c in BASELINES]
    return (f'With `T^_d/T_d` = 1.5, (36) gets {p[0]:.0f} N (rubber) and {p[1]:.0f} N (steel). '
            f'With `K^_r/K_r` = 2 it gets {p[2]:.0f} N and {p[3]:.1f} N. It '
            + ('stays best in all of these' if best else 'is not best in all of these')
            + f'. The baselines tuned from the same wrong estimates slow down to '
            f'{span(base)} N')


@figure('cmp_first_impact', 'compare')
def _cmp_first_impact(results):
    at03 = _case(results, 'E3', 'rubber T_d=0.3')[PAPER]['first_overshoot_pct']
    at06 = [_case(results, 'E3', f'{env} T_d=0.6')[PAPER]['first_overshoot_pct']
            for env in ('rubber', 'steel')]
    return f'{at03:.0f} % overshoot at 0.3 s and {span(at06)} % at 0.6 s'


@figure('cmp_first_impact_baselines', 'compare')
def _cmp_first_impact_baselines(results):
    others = [r.metrics['first_overshoot_pct'] for c, r in results.values()
              if c.controller in ('smith', 'proxy large B_x') and c.group != 'E5b']
    return span(others)


@figure('cmp_bias_0p6', 'compare')
def _cmp_bias_0p6(results):
    plateaus = [_case(results, 'E3', f'{env} T_d=0.6')[PAPER]['plateaus']
                for env in ('rubber', 'steel')]
    first = [abs(p[0]['steady_bias']) for p in plateaus]
    later = [abs(x['steady_bias']) for p in plateaus for x in p[1:]]
    return (f'a {span(first)} N bias at the end of the first (200 N) plateau ({span(later)} N '
            'on the later ones)')


@figure('cmp_chirp_smith', 'compare')
def _cmp_chirp_smith(results):
    runs = _chirp_runs(results)
    smith, paper = runs['smith'], runs[PAPER]
    stable = [c for c in (PAPER,) + BASELINES if runs[c]['contact_losses'] == 0]
    top = all(_chirp_gain(paper, x) >= max(_chirp_gain(runs[c], x) for c in stable)
              for x in (0.25, 0.4))
    lower = 'a lower' if smith['tracking_rms'] < paper['tracking_rms'] else 'a higher'
    less = 'less' if _chirp_gain(smith, 0.25) < _chirp_gain(paper, 0.25) else 'more'
    return (f"Smith has {lower} tracking RMS than (36) ({smith['tracking_rms']:.0f} N against "
            f"{paper['tracking_rms']:.0f} N), but {less} gain "
            f'at 0.25 Hz ({_chirp_gain(smith, 0.25):.2f} against {_chirp_gain(paper, 0.25):.2f})'
            '. (36) ' + ('keeps' if top else 'does not keep') + ' the highest gain of the '
            "paper's controllers and the baselines that keep contact at 0.25-0.4 Hz")


@figure('cmp_sluggish', 'compare')
def _cmp_sluggish(results):
    slow = ('admittance', 'pi')
    cases = [_case(results, 'E3', 'rubber T_d=0.3'), _steel_0p3(results)]
    rms = [runs[c]['steady_rms_max'] for runs in cases for c in slow]
    first = [runs[c]['first_contact'] for runs in cases for c in slow]
    under = [(cid, r.metrics['contact_losses']) for cid in _steps_cases(results)
             if cid[0] == 'deadtime_sweep' and cid[2] < 1.0
             for c, r in results.values()
             if c.controller in slow and (c.group, c.case, c.ratio) == cid]
    losses = [n for _, n in under if n > 0]
    return (f'{span(rms)} N steady RMS, first contact after {span(first, "{:.2g}")} s. With '
            f'under-estimated deadtime they lose contact in {len(losses)} of {len(under)} runs '
            f'({span(losses)} time{"s" if max(losses, default=0) > 1 else ""} each)')


@figure('cmp_smith_fragile', 'compare')
def _cmp_smith_fragile(results):
    bad = _case(results, 'deadtime_sweep', 'rubber', 0.75)['smith']
    exact = _case(results, 'deadtime_sweep', 'rubber', 1.0)['smith']
    return (f"{bad['steady_rms_max']:.0f} N RMS, {bad['oscillation_max']:.0f} N oscillation "
            f"against {exact['steady_rms_max']:.0f} N when exact")


# ---------------------------------------------------------------- first-contact: section 5
def _fc_rec_ref(result):
    _, config = result
    return _fc(result, config['recommended']), _fc(result, config['reference'])


def _fc_approach(result, controller):
    # the free approach of the 5 mm gap: first contact, s after the step
    return _g2([m['first_contact'] for cid, m in _fc(result, controller).items()
                if cid[3] == 0.005])


@figure('fc_approach_guard', 'first_contact')
def _fc_approach_guard(result):
    return _fc_approach(result, result[1]['recommended'])


@figure('fc_approach_ref', 'first_contact')
def _fc_approach_ref(result):
    return _fc_approach(result, result[1]['reference'])


@figure('fc_s5_peaks', 'first_contact')
def _fc_s5_peaks(result):
    rec, ref = _fc_rec_ref(result)
    guard = _fc(result, 'guard')
    at = ref[(1.2, 'rubber', 200.0, 0.0002)]['peak_ratio']
    losses = sum(m['contact_losses'] for m in rec.values())
    peaks = [span([m['peak_ratio'] for m in runs.values()], '{:.2f}')
             for runs in (rec, ref, guard)]
    return (f'{peaks[0]} `f_d` in all {len(rec)} cases (eq. (36): {peaks[1]}, {at:.2g} at 1.2 s '
            'on rubber) with ' + ('no contact loss' if losses == 0 else _losses(losses))
            + f'; the guard alone at {peaks[2]}')


@figure('fc_s5_retreat', 'first_contact')
def _fc_s5_retreat(result):
    rec, ref = _fc_rec_ref(result)
    worst = max(m['retreat_share'] for m in rec.values())
    lead = ('No approach sample falls' if worst == 0 else
            f'Up to {100 * worst:.0f} % of the approach samples fall')
    return (f'{lead} into the retreat branch (eq. (36): '
            f"{span([100 * m['retreat_share'] for m in ref.values()])} %)")


@figure('fc_s5_baselines', 'first_contact')
def _fc_s5_baselines(result):
    rec, _ = _fc_rec_ref(result)
    smith, large = _fc(result, 'smith'), _fc(result, 'proxy large B_x')
    peaks = [span([m['peak_ratio'] for m in runs.values()], '{:.2f}') for runs in (smith, large)]
    later = []
    for runs in (smith, large):
        ratio = [runs[cid]['t_09'] / rec[cid]['t_09'] for cid in runs]
        later.append(f'{_g2(ratio)}x (median {median(ratio):.2g}x)')
    lower = sum(smith[cid]['steady_rms'] < rec[cid]['steady_rms'] for cid in rec)
    return (f'(Smith {peaks[0]}, large `B_x` {peaks[1]} `f_d`) but reach 0.9 `f_d` later: '
            f"{later[0]} and {later[1]} the time of the guard with estimation; Smith's steady "
            f'error is lower in {lower} of the {len(rec)} runs')


@figure('fc_s5_accuracy', 'first_contact')
def _fc_s5_accuracy(result):
    rec, ref = _fc_rec_ref(result)
    guard = _fc(result, 'guard')
    tds = sorted({cid[0] for cid in ref})

    def rms(runs):
        return ' / '.join(_g2([m['steady_rms'] for cid, m in runs.items() if cid[0] == td])
                          for td in tds)
    return f'{rms(rec)} N against {rms(ref)} N for eq. (36). The guard alone has {rms(guard)} N'


@figure('fc_s5_estimates', 'first_contact')
def _fc_s5_estimates(result):
    rec, _ = _fc_rec_ref(result)
    td_err = [100 * m['td_error'] for m in rec.values()]
    return (f"`K^_r` ends within {100 * max(abs(m['k_error']) for m in rec.values()):.2g} % and "
            f"`T^_d` within {span(td_err, '{:+.0f}', ' to ').lstrip('+')} %")


@figure('fc_s5_priors', 'first_contact')
def _fc_s5_priors(result):
    names = ('`K^_r` x0.25', 'x4', '`T^_d` x0.5', 'x2')
    parts = []
    for name, prior in zip(names, _PRIORS):
        key = 'k_converged' if prior[0] == 'stiffness' else 'td_converged'
        times = [m[key] if math.isfinite(m[key]) else math.inf
                 for _, m in _fc_prior(result, prior)]
        parts.append(f'{median(times):.2g} / {max(times):.2g} s from {name}')
    n = sum(m['contact_losses'] for prior in _PRIORS for _, m in _fc_prior(result, prior))
    return (', '.join(parts[:-1]) + f' and {parts[-1]}; '
            + ('no run loses contact' if n == 0 else _losses(n)))


@figure('fc_s5_cost', 'first_contact')
def _fc_s5_cost(result):
    from hydro_force_control.study import first_contact
    rec, ref = _fc_rec_ref(result)
    ratio = [rec[cid]['t_09'] / ref[cid]['t_09'] for cid in rec]
    met = sum(r <= first_contact.T09_RATIO_LIMIT for r in ratio)
    return (f'{_g2(ratio)}x that of eq. (36) (median {median(ratio):.2g}x): the goal of '
            f'{first_contact.T09_RATIO_LIMIT:g}x is met in '
            + ('no case' if met == 0 else f'{met} of {len(ratio)} cases'))


@figure('fc_s5_floor', 'first_contact')
def _fc_s5_floor(result):
    from hydro_force_control.study import first_contact
    rec, ref = _fc_rec_ref(result)
    blocked = sum(1 for cid in rec if rec[cid]['floor_t09'] / ref[cid]['t_09']
                  > first_contact.T09_RATIO_LIMIT)
    over = [rec[cid]['t_09'] / rec[cid]['floor_t09'] for cid in rec]
    return (f'exceeds {first_contact.T09_RATIO_LIMIT:g}x in {blocked} of the {len(rec)} cases '
            f'(stiff block, small target, long deadtime, 5 mm gap), and the guard is '
            f'{_g2(over)}x above the floor')


@figure('fc_s5_stiff_prior', 'first_contact')
def _fc_s5_stiff_prior(result):
    from hydro_force_control.study import first_contact
    k = [m['k_converged'] for _, m in _fc_prior(result, ('stiffness', 4.0))]
    k = [t if math.isfinite(t) else math.inf for t in k]
    slow = [t for t in k if t > first_contact.STIFFNESS_WITHIN]
    return f'{_g2(slow)} s after contact in {len(slow)} of {len(k)} runs'


@figure('fc_s5_td_prior', 'first_contact')
def _fc_s5_td_prior(result):
    from hydro_force_control.study import first_contact
    runs = [(c.case_id[3], m['td_converged'] if math.isfinite(m['td_converged']) else math.inf)
            for c, m in _fc_prior(result, ('deadtime', 2.0))]
    slow = [(gap, t) for gap, t in runs if t > first_contact.DEADTIME_WITHIN]
    wide = [t for gap, t in slow if gap == 0.005]
    near = [t for gap, t in slow if gap != 0.005]
    text = f'{_g2(wide)} s in {_count(len(wide))} runs' if wide else 'in no run'
    if near:
        text += (f"; {_g2(near)} s {'once' if len(near) == 1 else f'in {len(near)} runs'} at "
                 '0.2 mm')
    return text


@figure('fc_s5_soft_peak', 'first_contact')
def _fc_s5_soft_peak(result):
    return _g2([m['peak_ratio'] for _, m in _fc_prior(result, ('stiffness', 0.25))])


# ---------------------------------------------------------------- calibration: valve openings
def _run(runs, exp_id, label):
    return next(r for r in runs[exp_id] if r.label == label)


def _openings(run):
    # |u| after the first contact (u is the spool opening as a share of the full stroke)
    tr = run.trace
    on = tr.in_contact & tr.active
    return 100 * np.abs(tr.u_applied[np.argmax(on):]) if on.any() else np.zeros(1)


@figure('cal_openings', 'calibration_runs')
def _cal_openings(r):
    runs = r['paper_lab']
    e2 = _openings(_run(runs, 'E2', 'Td=0.3 Bx=5e4')).max()
    stab = [_openings(_run(runs, 'E3', lab)) for lab in ('Td=0.3', 'Td=0.6', 'Td=1.2')]
    e1 = max(_openings(run).max() for run in runs['E1'])
    return (f"the 5e4 steps open the valve up to {e2:.1f} %, the stabilizer's pulses up to "
            f'{max(x.max() for x in stab):.1f} % (at `v_P`, `v_N`) with 90 % of the samples '
            f"below {max(np.percentile(x, 90) for x in stab):.2f} %, and E1's steps "
            f'{e1:.1f} %')


@figure('cal_plant_g0p5', 'calibration_runs')
def _cal_plant_g0p5(r):
    def first(runs):
        return _run(runs, 'E3', 'Td=0.3').metrics['first_overshoot_pct']
    lo, hi = first(r['paper_lab']), first(r['flow_gain_0p5'])
    steel = _run(r['flow_gain_0p5'], 'E1', 'steel').metrics
    ring = (f"{steel['contact_losses']} contact loss{'es' if steel['contact_losses'] != 1 else ''}"
            f", settling {num(steel['settling_time_max'], '{:.2f} s')}")
    return (f"multiplies E3's first-impact overshoot by {hi / lo:.1f} ({hi:.0f} % against "
            f'{lo:.0f} % at 0.3 s) and makes E1 on steel ring ({ring})')


@figure('cal_sweep_e1_converges', 'calibration')
def _cal_sweep_e1_converges(r):
    ok = [x['value'] for x in r['sweep']
          if _sweep_claim(x, 'E1(a)')[0] and _sweep_claim(x, 'E1(b)')[0]]
    return span(ok, '{:g}')


@figure('cal_sweep_e5b_0p5', 'calibration')
def _cal_sweep_e5b_0p5(r):
    def gain(value):
        x = next(y for y in r['sweep'] if y['value'] == value)
        return re.search(r'gain >= ([0-9.]+)', _sweep_claim(x, 'E5(b)')[1]).group(1)
    return f'{gain(0.5)} against {gain(0.3)}'


# ---------------------------------------------------------------- tune: docs/paper-notes.md
@figure('tune_finding4', 'tune')
def _tune_finding4(r):
    table = r['table']
    row = table[1e4]
    eig = sorted(row['eigenvalues'], key=lambda z: (z.imag == 0, z.real))
    pair = next(z for z in eig if z.imag > 0)
    reals = sorted((z.real for z in eig if z.imag == 0), key=abs, reverse=True)
    b_xs = ', '.join(f'{b:.0e}'.replace('e+0', 'e') for b in table)
    return (f"`Delta_3 = {sci(row['cond'])}` for `B_x = 1e4`, with eigenvalues "
            f'{pair.real:.1f} +- {pair.imag:.1f}j, '
            + ' and '.join(f'{x:.4g}' for x in reals)
            + '; the continuous delay margins at the low crossover are '
            + _and(f"{x['delay_margin']:.4f}" for x in table.values())
            + ' s, and the largest stable delays of the sampled loop '
            + _and(str(x['d_max']) for x in table.values()) + f' samples, for `B_x = {b_xs}`')


@figure('tune_dm_low_1e4', 'tune')
def _tune_dm_low_1e4(r):
    return f"{r['table'][1e4]['delay_margin']:.2g}"
