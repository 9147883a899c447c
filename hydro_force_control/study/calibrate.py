"""
The calibration study: the named results docs/calibration.md and docs/plant.md quote.

One result (:func:`doc_run`) of three parts:

- the committed search of ``experiments calibrate --minutes 40``
  (``docs/experiments/calibration/search.jsonl``, and the wall time its report states), read
  back with the search's own reader;
- the committed sweep ``experiments calibrate --sweep flow_gain=0.15,...,0.8``
  (``sweep-flow_gain.jsonl``);
- :data:`RERUNS`: the runs of E1-E3 whose traces the section quotes (valve openings, first
  impacts) and no log holds, on ``paper_lab`` and at the flow gain :data:`ALTERNATIVE_FLOW_GAIN`
  (seconds).

Rerunning the search (40 min) is the command's job, not the docs': ``make docs-check`` checks
that these readers and the reruns still give the committed ``docs/results/calibration.json``.
:func:`search_summary` and :func:`sweep_summary` are also what ``experiments calibrate`` writes
as ``results.json`` beside its reports (``tools.calibrate``).
"""

import math
from pathlib import Path
import re

from hydro_force_control.study.calibrate_report import best_records, read_sweep, tradeoffs
from hydro_force_control.study.calibrate_search import (base_values, candidate_runs, read_log,
                                                        Settings)
from hydro_force_control.study.experiments import Experiment, run_experiment
from hydro_force_control.study.results import ROOT, Value
from hydro_force_control.text import markdown_table
import numpy as np

#: The committed output of the search and of the flow-gain sweep.
CALIBRATION = ROOT / 'docs' / 'experiments' / 'calibration'
SEARCH_LOG, SEARCH_REPORT, SWEEP_LOG = 'search.jsonl', 'calibration.md', 'sweep-flow_gain.jsonl'
#: The alternative the docs weigh against ``paper_lab``'s 0.3 (a value of the sweep).
ALTERNATIVE_FLOW_GAIN = 0.5
#: experiment -> the runs of it the docs quote, on ``paper_lab`` and at the alternative gain.
RERUNS = {'paper_lab': {'E1': ('rubber', 'steel'), 'E2': ('Td=0.3 Bx=5e4',),
                        'E3': ('Td=0.3', 'Td=0.6', 'Td=1.2')},
          'flow_gain_0p5': {'E1': ('steel',), 'E3': ('Td=0.3',)}}
_PLANTS = {'paper_lab': {}, 'flow_gain_0p5': {'flow_gain': ALTERNATIVE_FLOW_GAIN}}
#: The share of the samples the openings' percentile leaves below it (%).
OPENING_PERCENTILE = 90.0
#: A dimension of the best candidate further than this (relative) from the base counts as
#: changed; the docs name those.
CHANGED = 0.1
#: The changed dimensions the docs quote: name -> (key, factor to the unit, unit).
QUOTED = {'flow_gain': ('flow_gain', 1.0, ''),
          'friction_smoothing_velocity': ('pre_sliding_velocity', 1e3, 'mm/s'),
          'rubber.environment_damping': ('rubber_damping', 1.0, 'N s/m')}


# ---------------------------------------------------------------- reading the committed output
def read_search(directory=CALIBRATION, settings=None):
    """
    Return ``{'settings', 'records', 'wall_time'}`` of the committed search in ``directory``.

    The log holds each candidate's worker time, not the run's wall time: that comes from the
    report's header (``..., 40.8 min of wall time in this run.``); ``ValueError`` in one line
    when the log or that header is missing.
    """
    directory = Path(directory)
    settings = Settings() if settings is None else settings
    log, report = directory / SEARCH_LOG, directory / SEARCH_REPORT
    if not log.exists():
        raise ValueError(f'{log}: missing (written by `experiments calibrate`)')
    records = read_log(log, settings)
    try:
        wall = re.search(r'([0-9.]+) min of wall time', report.read_text())
    except FileNotFoundError:
        raise ValueError(f'{report}: missing (written by `experiments calibrate`)') from None
    if wall is None:
        raise ValueError(f'{report}: no "N min of wall time" in its header')
    return {'settings': settings, 'records': records, 'wall_time': 60.0 * float(wall.group(1))}


def rerun(jobs=2):
    """Run :data:`RERUNS`; return ``{plant: {experiment: {label: RunResult}}}``."""
    settings = Settings()
    runs = [(plant, exp_id, label, scenario)
            for plant, experiments in RERUNS.items()
            for exp_id, labels in experiments.items()
            for label, scenario in candidate_runs(settings, _PLANTS[plant], exp_id, labels)]
    # One pool for all of them (the runs are independent and deterministic).
    done = run_experiment(Experiment('calibration', '', '', tuple(
        (f'{plant} {exp_id} {label}', scenario) for plant, exp_id, label, scenario in runs)),
        jobs=jobs)
    out = {}
    for (plant, exp_id, label, _), result in zip(runs, done):
        out.setdefault(plant, {}).setdefault(exp_id, {})[label] = result
    return out


def doc_run(jobs=2, directory=CALIBRATION):
    """Return the committed search and sweep in ``directory`` and the :data:`RERUNS`."""
    return {'search': read_search(directory), 'sweep': read_sweep(Path(directory) / SWEEP_LOG),
            'runs': rerun(jobs)}


# ---------------------------------------------------------------- the search
def _held(record):
    return [i for i, v in record['claims'].items() if v[0]]


def _failed(record):
    return [i for i, v in record['claims'].items() if not v[0]]


def search_summary(settings, records, wall_time):
    """
    Return the named results of a search's ``records`` (``{key: Value}``).

    ``wall_time`` (s) is the search's wall time; ``ValueError`` when the log has no base
    candidate or no complete one.
    """
    complete = [r for r in records if r['complete']]
    gen0 = sorted((r for r in records if r['generation'] == 0), key=lambda r: r['index'])
    if not complete or not gen0 or gen0[0]['index'] != 0:
        raise ValueError('the search log has no complete candidate or no base candidate yet')
    base, best = gen0[0], best_records(records, 1)[0]
    worker = sum(r['wall_time'] for r in records)
    out = {
        'search_candidates': Value(len(records), '', 'candidates evaluated'),
        'search_complete': Value(len(complete), '', 'candidates run on every experiment'),
        'search_stopped_early': Value(len(records) - len(complete), '',
                                      'candidates stopped early (failing too many claims)'),
        'search_wall_time': Value(wall_time / 60.0, 'min',
                                  'wall time of the (last) run of the search'),
        'search_worker_time': Value(worker / 60.0, 'min', 'worker time of all candidates'),
        'search_claims_total': Value(base['total'], '', 'claims a candidate is scored on'),
        'search_base_held': Value(base['held'], '', 'claims the base preset holds'),
        'search_base_fails': Value(_failed(base), '', 'claims the base preset fails'),
        'search_base_failed': Value(len(_failed(base)), '', 'how many claims it fails'),
        'search_best_held': Value(best['held'], '', 'claims the best candidate holds'),
        'search_best_fails': Value(_failed(best), '', 'claims the best candidate fails'),
        'search_best_gains': Value([i for i in _held(best) if i in _failed(base)], '',
                                   'claims the best holds and the base fails'),
        'search_best_losses': Value([i for i in _failed(best) if i in _held(base)], '',
                                    'claims the best fails and the base holds'),
        'search_best_values': Value(best['values'], 'SI',
                                    "the best candidate's values (each in its field's unit)"),
        'search_never_held': Value([c for c, share, _, _ in tradeoffs(records) if share == 0.0],
                                   '', 'claims no complete candidate holds'),
    }
    base_of = base_values(settings)
    changed, rest = [], 0.0
    for d in settings.space:
        # relative to the base value (to the range's top where the base is 0: an off branch)
        change = abs(best['values'][d.name] - base_of[d.name]) / (abs(base_of[d.name]) or d.hi)
        if change > CHANGED:
            changed.append(d.name)
        else:
            rest = max(rest, change)
    out['search_best_changed'] = Value(changed, '', 'dimensions of the best candidate more '
                                       f'than {CHANGED:.0%} from the base')
    out['search_best_rest_change'] = Value(100.0 * rest, '%', 'largest relative change of the '
                                           "best candidate's other dimensions")
    for name, (key, factor, unit) in QUOTED.items():
        if name in base_of:
            out[f'search_best_{key}'] = Value(best['values'][name] * factor, unit,
                                              f'{name} of the best candidate')
            out[f'search_base_{key}'] = Value(base_of[name] * factor, unit,
                                              f'{name} of the base preset')
    # The argued starting points (generation 0 after the base): those of the valve's
    # characteristic, and the viscoelastic rubber alone.
    by_index = {r['index']: r for r in gen0}
    seeds = [(seed, by_index[i + 1]) for i, seed in enumerate(settings.seeds)
             if i + 1 in by_index]
    rubber = [r for seed, r in seeds if all(k.startswith('rubber.') for k, _ in seed)]
    out['search_valve_seeds_held'] = Value(
        [r['held'] for seed, r in seeds if any(k.startswith('flow_gain') for k, _ in seed)],
        '', 'claims held by the seeds that change the flow characteristic')
    out['search_rubber_seed_held'] = Value(rubber[0]['held'] if len(rubber) == 1 else None, '',
                                           'claims held by the viscoelastic-rubber seed')
    out['search_rubber_seed_fails'] = Value(_failed(rubber[0]) if len(rubber) == 1 else None,
                                            '', 'claims the viscoelastic-rubber seed fails')
    return out


# ---------------------------------------------------------------- the sweep
def _reading(record, claim, pattern):
    """Return the match of ``pattern`` in ``claim``'s reading; ``ValueError`` in one line."""
    measured = record['claims'][claim][2]
    m = re.search(pattern, measured)
    if m is None:
        raise ValueError(f"sweep {record['name']} = {record['value']:g}: {claim} reads "
                         f'{measured!r}, not {pattern!r}')
    return m


def _seconds(text):
    return None if text == 'never' else float(text)


#: Plant fields that are ratios (unit ''); the others are in their SI unit.
RATIOS = ('flow_gain', 'flow_gain_knee', 'flow_gain_at_knee', 'spool_dead_zone', 'air_fraction')


def sweep_summary(records):
    """
    Return the named results of a sweep's ``records`` (``{key: Value}``).

    The per-value readings of the claims that pull the flow gain (E1, E2(c), E4(b), E5(b))
    are parsed from the scorecard's text where the sweep scored them.
    """
    names = {r['name'] for r in records}
    if len(names) != 1:
        raise ValueError(f'a sweep is of one parameter, got {sorted(names)}')
    name = names.pop()
    unit = '' if name in RATIOS else 'SI'
    values = [r['value'] for r in records]
    held = [r['held'] for r in records]
    most = values[held.index(max(held))]
    claims = set(records[0]['claims'])

    def holding(claim):
        return [r['value'] for r in records if r['claims'][claim][0]]

    out = {'sweep_parameter': Value(name, '', 'the swept plant field'),
           'sweep_values': Value(values, unit, "its values (in the field's unit)"),
           'sweep_held': Value(held, '', 'claims held at each value'),
           'sweep_claims_total': Value(records[0]['total'], '', 'claims scored'),
           'sweep_fails': Value([_failed(r) for r in records], '', 'claims failed at each value'),
           'sweep_most_held_value': Value(most, unit, 'the (first) value holding the most')}
    if 'E2(c)' in claims:
        e2c = [_reading(r, 'E2(c)', r'settles in (never|[0-9.]+)(?: s)?, overshoot ([0-9]+) %')
               for r in records]
        out['sweep_e2c_settling'] = Value([_seconds(m.group(1)) for m in e2c], 's',
                                          'E2(c): settling of B_x = 5e4 at T_d = 0.3 s')
        out['sweep_e2c_overshoot'] = Value([float(m.group(2)) for m in e2c], '%',
                                           'E2(c): its overshoot')
        out['sweep_e2c_last_holding'] = Value(max(holding('E2(c)'), default=None), unit,
                                              'the largest value at which E2(c) holds')
    if 'E5(b)' in claims:
        out['sweep_e5b_gain'] = Value(
            [float(_reading(r, 'E5(b)', r'gain >= ([0-9.]+)').group(1)) for r in records], '',
            'E5(b): smallest gain up to 0.2 Hz')
        out['sweep_e5b_first_holding'] = Value(next(iter(holding('E5(b)')), None), unit,
                                               'the smallest value at which E5(b) holds')
    if 'E4(b)' in claims:
        out['sweep_e4b_best_estimate'] = Value(
            [float(_reading(r, 'E4(b)', r'best T\^_d = ([0-9.]+) s').group(1)) for r in records],
            's', 'E4(b): the best T^_d for T_d = 0.6 s')
        out['sweep_e4b_first_holding'] = Value(next(iter(holding('E4(b)')), None), unit,
                                               'the smallest value at which E4(b) holds')
    if {'E1(a)', 'E1(b)'} <= claims:
        out['sweep_e1_converges'] = Value(
            [v for v in holding('E1(a)') if v in holding('E1(b)')], unit,
            'the values at which E1 converges on rubber (a) and steel (b)')
    if 'E1(c)' in claims:
        rubber = [[_seconds(x.strip()) for x in
                   _reading(r, 'E1(c)', r'rubber ([^;]*?) s(?:;|$)').group(1).split(',')]
                  for r in records]
        out['sweep_e1c_rubber_settling'] = Value(rubber, 's',
                                                 "E1(c): each rubber step's settling time")
        finite = [max(x for x in times if x is not None) if any(x is not None for x in times)
                  else None for times in rubber]
        settled = [x for times in rubber for x in times if x is not None]
        out['sweep_e1c_rubber_settling_fastest'] = Value(min(settled, default=None), 's',
                                                         'fastest rubber step of the sweep')
        out['sweep_e1c_rubber_settling_slowest'] = Value(max(settled, default=None), 's',
                                                         'slowest rubber step of the sweep')
        slowest = max(range(len(records)), key=lambda i: -1.0 if finite[i] is None
                      else finite[i])
        best = records[held.index(max(held))]
        out['sweep_e1c_slowest_value'] = Value(values[slowest], unit,
                                               'the value with the slowest rubber step')
        out['sweep_e1c_slowest_lost'] = Value(
            [i for i in _failed(records[slowest]) if i in _held(best)], '',
            'claims failed there that the value holding the most holds')
    return out


def _sweep_at(values, value, key):
    i = next((i for i, v in enumerate(values['sweep_values']) if math.isclose(v, value)), None)
    if i is None:
        raise ValueError(f'the sweep has no value {value:g}')
    return values[key][i]


# ---------------------------------------------------------------- the reruns
def _openings(run):
    # |u| after the first contact (u is the spool opening as a share of the full stroke), %
    tr = run.trace
    on = tr.in_contact & tr.active
    return 100.0 * np.abs(tr.u_applied[np.argmax(on):]) if on.any() else np.zeros(1)


def runs_summary(runs):
    """Return the named results of :func:`rerun`'s runs (``{key: Value}``)."""
    lab = runs['paper_lab']
    stab = [_openings(lab['E3'][t]) for t in ('Td=0.3', 'Td=0.6', 'Td=1.2')]
    first = {k: r['E3']['Td=0.3'].metrics['first_overshoot_pct'] for k, r in runs.items()}
    steel = {k: r['E1']['steel'].metrics for k, r in runs.items()}
    g = f'flow gain {ALTERNATIVE_FLOW_GAIN:g}'
    return {
        'opening_percentile': Value(OPENING_PERCENTILE, '%', 'the percentile of the openings'),
        'opening_e2_bx_5e4_max': Value(_openings(lab['E2']['Td=0.3 Bx=5e4']).max(), '%',
                                       'largest valve opening of E2 B_x = 5e4 at 0.3 s'),
        'opening_e3_max': Value(max(x.max() for x in stab), '%',
                                "largest opening of the stabilizer's pulses (E3)"),
        'opening_e3_percentile': Value(
            max(np.percentile(x, OPENING_PERCENTILE) for x in stab), '%',
            'that percentile of the E3 openings (the largest of 0.3, 0.6, 1.2 s)'),
        'opening_e1_max': Value(max(_openings(r).max() for r in lab['E1'].values()), '%',
                                "largest opening of E1's steps"),
        'e3_first_overshoot_paper_lab': Value(first['paper_lab'], '%',
                                              'E3 at 0.3 s: first-impact overshoot'),
        'e3_first_overshoot_flow_gain_0p5': Value(first['flow_gain_0p5'], '%',
                                                  f'the same at {g}'),
        'e3_first_overshoot_ratio': Value(first['flow_gain_0p5'] / first['paper_lab'], '',
                                          f'the overshoot at {g} over paper_lab'),
        'e1_steel_contact_losses_paper_lab': Value(steel['paper_lab']['contact_losses'], '',
                                                   'E1 on steel: contact losses'),
        'e1_steel_contact_losses_flow_gain_0p5': Value(steel['flow_gain_0p5']['contact_losses'],
                                                       '', f'the same at {g}'),
        'e1_steel_settling_max_paper_lab': Value(steel['paper_lab']['settling_time_max'], 's',
                                                 'E1 on steel: slowest settling'),
        'e1_steel_settling_max_flow_gain_0p5': Value(
            steel['flow_gain_0p5']['settling_time_max'], 's', f'the same at {g}'),
    }


def summary(result):
    """Return the named results of :func:`doc_run` (``{key: Value}``)."""
    search = result['search']
    out = search_summary(search['settings'], search['records'], search['wall_time'])
    out.update(sweep_summary(result['sweep']))
    if out['sweep_parameter'].value != 'flow_gain':
        raise ValueError(f"the sweep is of {out['sweep_parameter'].value}, not flow_gain")
    values = {k: v.value for k, v in out.items()}
    out['sweep_e5b_gain_paper_lab'] = Value(
        _sweep_at(values, base_values(search['settings'])['flow_gain'], 'sweep_e5b_gain'), '',
        "E5(b)'s gain up to 0.2 Hz at paper_lab's flow gain")
    out['sweep_e5b_gain_flow_gain_0p5'] = Value(
        _sweep_at(values, ALTERNATIVE_FLOW_GAIN, 'sweep_e5b_gain'), '',
        f'the same at flow gain {ALTERNATIVE_FLOW_GAIN:g}')
    out.update(runs_summary(result['runs']))
    return out


# ---------------------------------------------------------------- the sweep's table
def _sweep_table(values):
    gains, held, fails = values['sweep_values'], values['sweep_held'], values['sweep_fails']
    n, most = len(gains), max(held)
    best = held.index(most)

    def holds(i, claim):
        return claim not in fails[i]

    def bold(text, yes):
        return f'**{text}**' if yes else str(text)

    # E2(c) spelled out where the most claims hold and where it first fails above that value
    first_no = next((i for i in range(n) if gains[i] > gains[best] and not holds(i, 'E2(c)')),
                    None)

    def e2c(i):
        settle, over = values['sweep_e2c_settling'][i], values['sweep_e2c_overshoot'][i]
        settle_text = 'never' if settle is None else f'{settle:.2f}'
        if holds(i, 'E2(c)'):
            return f'yes ({settle_text} s, {over:.0f} %)' if held[i] == most else 'yes'
        if i == first_no:
            tail = 'never settles' if settle is None else f'settles in {settle_text} s'
            return f'no ({over:.0f} %, {tail})'
        return 'no'

    def e1ab(i):
        a, b = holds(i, 'E1(a)'), holds(i, 'E1(b)')
        return 'yes' if a and b else ('no' if not (a or b) else
                                      ('steel: no' if a else 'rubber: no'))

    def e1c(i):
        times = [x for x in values['sweep_e1c_rubber_settling'][i] if x is not None]
        if not times:
            return 'never'
        lo, hi = f'{min(times):.2f}', f'{max(times):.2f}'
        return f'{lo} s' if lo == hi else f'{lo}-{hi} s'

    def yes(i, claim):
        return 'yes' if holds(i, claim) else 'no'

    e5b = values['sweep_e5b_first_holding']
    e4b = values['sweep_e4b_first_holding']
    rows = [('claims held',) + tuple(bold(held[i], held[i] == most) for i in range(n)),
            ('E2(c): B_x = 5e4 good at 0.3 s',) + tuple(e2c(i) for i in range(n)),
            ('E5(b): gain up to 0.2 Hz (>= 0.8)',) + tuple(
                bold(f"{values['sweep_e5b_gain'][i]:.2f}", gains[i] == e5b) for i in range(n)),
            ('E4(b): best T^_d for T_d = 0.6 s',) + tuple(
                bold(f"{values['sweep_e4b_best_estimate'][i]:g}", gains[i] == e4b)
                for i in range(n)),
            ('E4(e): over-estimate leaves a bias',) + tuple(yes(i, 'E4(e)') for i in range(n)),
            ('E1(a)/(b): converges',) + tuple(e1ab(i) for i in range(n)),
            ('E1(c): rubber settling (0.5-1.0 s)',) + tuple(e1c(i) for i in range(n))]
    return markdown_table(('flow gain',) + tuple(f'{g:g}' for g in gains), rows)


#: The blocks of the docs rendered from this study's results (``tools.docs``).
DOC_BLOCKS = {'calibration-sweep-table': ('calibration', _sweep_table)}
