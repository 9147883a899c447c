"""
Comparison of the paper's controller with the baselines on E3-E5 and on estimate errors.

``experiments compare --out DIR [--quick]`` (``tools.compare``) runs every controller of
``config/compare.yaml`` on:

- E3: rubber at ``T_d = 0.3`` and ``0.6`` s, steel at 0.6 s, ``T^_d = T_d``, the paper's
  ``K^_r = 5e5`` on both environments;
- the deadtime-estimate sweep ``T^_d / T_d`` in 0.5 .. 1.5 at ``T_d = 0.3`` s and the
  stiffness-estimate sweep ``K^_r / K_r`` in 0.5 .. 2 (``K_r`` from the plant preset), on rubber
  and steel, with a shorter step profile;
- E5(b): the chirp at ``T_d = T^_d`` = 0.6 s, one run per controller.

Every baseline re-tunes itself from ``T^_d`` and ``K^_r`` by its rule (``baselines``). The runs
go to worker processes like ``experiments.run_experiment``. This module holds the runs and
:func:`summary`, the named results of ``docs/results/compare.json`` (``study.results``);
``study.compare_verdict`` scores and ranks them, ``study.compare_report`` writes the report's
tables and plots.
"""

from dataclasses import dataclass
import math
import re
from typing import Optional

from hydro_force_control.algorithms import ALGORITHMS
from hydro_force_control.resources import config_dir
from hydro_force_control.sim.plant import PlantParams
from hydro_force_control.sim.scenario import Scenario
# score, verdict and near_best are the comparison's API (compare.verdict(...)): re-exported.
from hydro_force_control.study.compare_verdict import (  # noqa: F401
    controllers_of, EQ13_LABEL, GUARD_LABEL, NEAR_BEST, near_best, near_best_rows, PAPER_LABEL,
    ranking, score, verdict, verdict_lines)
from hydro_force_control.study.experiments import Experiment, run_experiment
from hydro_force_control.study.results import Value
from hydro_force_control.yamlio import load_study_file
import numpy as np

CONFIG_PATH = config_dir() / 'compare.yaml'

GROUPS = ('E3', 'deadtime_sweep', 'stiffness_sweep', 'E5b')
GROUP_TITLES = {
    'E3': 'E3: software deadtime, T^_d = T_d',
    'deadtime_sweep': 'Deadtime estimate error T^_d / T_d at T_d = 0.3 s',
    'stiffness_sweep': 'Stiffness estimate error K^_r / K_r at T_d = T^_d = 0.3 s',
    'E5b': 'E5(b): chirp, T_d = T^_d = 0.6 s',
}


@dataclass(frozen=True)
class Case:
    """One run of the comparison: which group, case and controller, and its scenario."""

    group: str
    case: str                 # e.g. 'rubber T_d=0.3' or 'rubber' (sweeps)
    controller: str           # the controller's label
    scenario: Scenario
    ratio: Optional[float] = None  # the swept ratio (sweeps only)

    @property
    def key(self):
        """Return a unique, readable id of the run."""
        x = '' if self.ratio is None else f' x{self.ratio:g}'
        return f'{self.group} {self.case}{x} | {self.controller}'


# ---------------------------------------------------------------- the set of runs
def load_config(path=CONFIG_PATH, quick=False):
    """Read the comparison file; with ``quick`` its ``quick`` mapping replaces top-level keys."""
    spec = load_study_file(path, ('controllers', 'base', 'e3', 'sweep_profile', 'deadtime_sweep',
                                  'stiffness_sweep', 'chirp'), quick)
    # Every registered force controller takes part: the file gives labels and settings to
    # those that need them (the paper's two variants); any other one runs under its registry
    # name. An excitation (the identification run) tracks no target: it does not compete.
    listed = {c.get('algorithm') for c in spec['controllers']}
    spec['controllers'] = list(spec['controllers']) + [
        {'label': name, 'algorithm': name} for name, entry in ALGORITHMS.items()
        if name not in listed and entry.kind == 'force control']
    labels = [c.get('label') for c in spec['controllers']]
    if PAPER_LABEL not in labels:
        raise ValueError(f'{path}: controllers must include {PAPER_LABEL!r}')
    if len(set(labels)) != len(labels):
        raise ValueError(f'{path}: controller labels must be unique, got {labels}')
    return spec


def _merge(a, b):
    """Return ``a`` updated by ``b`` recursively (mappings merge except ``target``)."""
    out = dict(a)
    for key, value in b.items():
        if key != 'target' and isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def make_scenario(config, controller, name, environment, deadtime, estimated_deadtime,
                  estimated_stiffness=None, extra=None):
    """
    Return the :class:`Scenario` of ``controller`` (an entry of ``config['controllers']``).

    The base of ``config`` with ``extra`` merged in, on ``environment`` of ``paper_lab`` with
    software deadtime ``deadtime`` and the estimates ``T^_d``, ``K^_r`` given.
    """
    spec = _merge(config['base'], extra or {})
    spec = _merge(spec, {'name': name, 'deadtime': deadtime,
                         'plant': {'preset': 'paper_lab', 'environment': environment},
                         'controller': {'estimated_deadtime': estimated_deadtime}})
    if estimated_stiffness is not None:
        spec['controller']['estimated_stiffness'] = estimated_stiffness
    spec['controller'].update(controller.get('controller', {}))
    spec['algorithm'] = {'name': controller['algorithm'], **controller.get('options', {})}
    return Scenario.from_dict(spec)


def build_cases(config, controllers=None):
    """
    Return the list of :class:`Case` of the comparison described by ``config``.

    ``controllers`` (labels) restricts the controller set. The true ``K_r`` of a sweep is the
    preset's ``environment_stiffness``; ``T^_d = T_d`` outside the deadtime sweep.
    """
    ctrls = [c for c in config['controllers']
             if controllers is None or c['label'] in controllers]
    if controllers is not None:
        missing = sorted(set(controllers) - {c['label'] for c in ctrls})
        if missing:
            raise ValueError(f'unknown controllers {missing}; choose from '
                             f"{[c['label'] for c in config['controllers']]}")
    cases = []
    for c in ctrls:
        for row in config['e3']:
            cases.append(Case('E3', row['label'], c['label'], make_scenario(
                config, c, f"E3 {row['label']} {c['label']}", row['environment'],
                row['deadtime'], row['deadtime'])))
        profile = config['sweep_profile']
        for group, key in (('deadtime_sweep', 'deadtime'), ('stiffness_sweep', 'stiffness')):
            sweep = config[group]
            td = float(sweep['deadtime'])
            for env in sweep['environments']:
                k_true = PlantParams.preset('paper_lab', environment=env).environment_stiffness
                for ratio in sweep['ratios']:
                    ratio = float(ratio)
                    est_td = ratio * td if key == 'deadtime' else td
                    est_k = ratio * k_true if key == 'stiffness' else k_true
                    cases.append(Case(group, env, c['label'], make_scenario(
                        config, c, f"{group} {env} x{ratio:g} {c['label']}", env, td, est_td,
                        est_k, profile), ratio))
        chirp = config['chirp']
        cases.append(Case('E5b', chirp['label'], c['label'], make_scenario(
            config, c, f"{chirp['label']} {c['label']}", chirp['environment'],
            chirp['deadtime'], chirp['deadtime'],
            extra={'duration': chirp['duration'], 'target': chirp['target']})))
    return cases


def run_cases(cases, jobs=2, progress=None):
    """
    Simulate every case and return ``{case.key: (case, RunResult)}``.

    Runs go longest first to ``jobs`` worker processes (``experiments.run_experiment``), so
    the long chirps do not finish last on one core. ``progress(done, total, case, result)``.
    """
    order = sorted(range(len(cases)), key=lambda i: -cases[i].scenario.duration)
    experiment = Experiment(id='compare', title='controller comparison', paper='',
                            runs=tuple((cases[i].key, cases[i].scenario) for i in order))
    by_key = {c.key: c for c in cases}

    def report(done, total, result):
        if progress:
            progress(done, total, by_key[result.label], result)

    results = run_experiment(experiment, jobs=jobs, progress=report)
    out = {}
    for result in results:
        case = by_key[result.label]
        result.metrics.update(extra_metrics(case, result))
        out[case.key] = (case, result)
    return {c.key: out[c.key] for c in cases}


def extra_metrics(case, result):
    """
    Return metrics the comparison adds to ``metrics.evaluate``.

    ``first_contact`` (s after the start, nan without contact); ``plateaus_settled``
    ('settled/total'); ``tracking_rms`` (N): RMS of ``f - f_d`` while the controller runs (from
    the chirp's start for a chirp: the chirp's score).
    """
    tr, sc = result.trace, result.scenario
    active = tr.active
    on = tr.in_contact & active
    first = float(tr.t[np.argmax(on)] - sc.start_time) if on.any() else math.nan
    if sc.target.kind == 'chirp':
        mask = active & (tr.t >= sc.target.start)
    else:
        mask = active
    err = tr.f[mask] - tr.f_d[mask]
    plateaus = result.metrics.get('plateaus') or []
    settled = sum(1 for p in plateaus if math.isfinite(p['settling_time']))
    return {'first_contact': first,
            'plateaus_settled': f'{settled}/{len(plateaus)}' if plateaus else None,
            'tracking_rms': float(np.sqrt(np.mean(err ** 2))) if len(err) else math.nan}


# ---------------------------------------------------------------- named results
def doc_run(jobs=2):
    """Return the runs of ``experiments compare`` with its defaults (every controller, case)."""
    return run_cases(build_cases(load_config()), jobs=jobs)


#: The chirp frequencies (Hz) whose gain the summary names (the cycle nearest each one).
CHIRP_FREQUENCIES = (0.125, 0.25, 0.4)
#: Key fragments of the paper's controllers; a baseline's is its algorithm's name.
ROLES = {PAPER_LABEL: 'eq36', EQ13_LABEL: 'eq13', GUARD_LABEL: 'guard'}
#: The baselines the docs name (algorithms); :func:`summary` needs them and the paper's three.
NAMED_BASELINES = ('proxy_large_bx', 'smith', 'admittance', 'pi')
#: The estimate ratio of "halved estimates" in both sweeps.
HALVED = 0.5


def _tag(x):
    return f'{x:g}'.replace('.', 'p')


def case_tag(case):
    """
    Return the key fragment of ``case``'s case (a :class:`Case`).

    ``e3_rubber_td_0p3`` (E3, environment, ``T_d``), ``td_sweep_steel_x1p5`` (``T^_d/T_d``),
    ``kr_sweep_rubber_x2`` (``K^_r/K_r``), ``chirp``.
    """
    env = case.scenario.plant.environment
    if case.group == 'E3':
        return f'e3_{env}_td_{_tag(case.scenario.deadtime)}'
    if case.group == 'deadtime_sweep':
        return f'td_sweep_{env}_x{_tag(case.ratio)}'
    if case.group == 'stiffness_sweep':
        return f'kr_sweep_{env}_x{_tag(case.ratio)}'
    return 'chirp'


def controller_key(case):
    """Return the key fragment of ``case``'s controller: :data:`ROLES`, else its algorithm."""
    if case.controller in ROLES:
        return ROLES[case.controller]
    if case.scenario.algorithm != 'paper':
        return case.scenario.algorithm
    return re.sub(r'[^a-z0-9]+', '_', case.controller.lower()).strip('_')


class _Index:
    """The metrics of the runs by case tag and controller key."""

    def __init__(self, results):
        self.metrics, self.cases, self.labels, self.baselines = {}, {}, {}, []
        for case, result in results.values():
            tag, key = case_tag(case), controller_key(case)
            if self.labels.setdefault(key, case.controller) != case.controller:
                raise ValueError(f'compare summary: controllers {self.labels[key]!r} and '
                                 f'{case.controller!r} have the same key {key!r}')
            runs = self.metrics.setdefault(tag, {})
            if key in runs:
                raise ValueError(f'compare summary: two runs are {tag} {key} ({case.key})')
            runs[key] = result.metrics
            self.cases.setdefault(tag, case)
            if case.scenario.algorithm != 'paper' and key not in self.baselines:
                self.baselines.append(key)
        self.key = {label: key for key, label in self.labels.items()}

    def tags(self, group=None, env=None):
        """Return the case tags of ``group`` (all steps cases when None) on ``env``."""
        return [t for t, c in self.cases.items()
                if (c.group == group if group else c.group != 'E5b')
                and (env is None or c.scenario.plant.environment == env)]

    def ranked_baselines(self, tag):
        """Return the baseline keys of case ``tag`` ranked by :func:`score`, best first."""
        return sorted(self.baselines, key=lambda b: score(self.metrics[tag][b]))


def _settled(metrics):
    return sum(1 for p in metrics['plateaus'] if math.isfinite(p['settling_time']))


def _gain(metrics, frequency):
    cycles = metrics.get('chirp') or []
    if not cycles:
        return None
    return min(cycles, key=lambda c: abs(c['frequency'] - frequency))['gain']


def summary(results):
    """
    Return the comparison's named results (``{key: Value}``; ``docs/results/compare.json``).

    Counts over all cases (wins, near-best, contact losses per controller), the ranking of every
    case (the verdict's input, :func:`verdict_lines`), and per case (:func:`case_tag`) the steady
    RMS errors of (36), of the guarded (36) and of the best baseline; E3's overshoots, settled
    plateaus, first contacts and biases; the sweeps' spans; the chirp's tracking error and
    gains. A value of a case the runs do not have (``--quick``) is left out. Raises
    ``ValueError`` when a controller the docs name did not run.
    """
    idx = _Index(results)
    missing = [k for k in (*ROLES.values(), *NAMED_BASELINES) if k not in idx.labels]
    if missing:
        raise ValueError(f'compare summary: no runs of {", ".join(missing)} (the summary names '
                         'every controller of config/compare.yaml)')
    out = {}

    def put(key, value, unit, what):
        out[key] = Value(value, unit, what)

    rows, controllers = ranking(results), controllers_of(results)
    put('runs', len(results), '', 'simulated runs: every controller on every case')
    put('cases', len(rows), '', 'cases: the E3 runs, the sweep points and the chirp')
    put('controllers', controllers, '', 'controller labels, in the order of the comparison file')
    put('controller_keys', [idx.key[c] for c in controllers], '',
        'their key fragments, same order (eq36, eq13, guard, else the algorithm)')
    put('baselines', [idx.labels[b] for b in idx.baselines], '',
        "the baselines: the controllers that are not the paper's law")
    put('ranking', rows, 'N', "every case's runs by the score, best first: contact losses "
        'last, then the worst steady RMS error (steps) or the tracking RMS error (chirp)')
    _wins(rows, controllers, idx, results, put)
    _steps(idx, put)
    for deadtime in sorted({idx.cases[t].scenario.deadtime for t in idx.tags('E3')}):
        _e3_at(idx, deadtime, put)
    _sweeps(idx, put)
    _chirp(idx, put)
    _baselines(idx, put)
    return out


def _wins(rows, controllers, idx, results, put):
    for label in controllers:
        key = idx.key[label]
        runs = [r.metrics for c, r in results.values() if c.controller == label]
        put(f'{key}_best_cases', sum(1 for row in rows if row['runs'][0]['controller'] == label),
            '', f'cases {label} wins')
        put(f'{key}_near_best_cases', near_best_rows(rows, label)[0], '',
            f'cases in which {label} is best or within {100 * NEAR_BEST:.0f} % of the best')
        put(f'{key}_contact_losses', sum(m['contact_losses'] for m in runs), '',
            f'contact losses of {label}, all cases')
        put(f'{key}_lost_contact_cases', sum(1 for m in runs if m['contact_losses'] > 0), '',
            f'cases in which {label} loses contact')
    field = {PAPER_LABEL} | {idx.labels[b] for b in idx.baselines}
    put('eq36_best_against_baselines_cases',
        sum(1 for row in rows
            if next(r for r in row['runs'] if r['controller'] in field)['controller']
            == PAPER_LABEL), '', 'cases (36) wins when ranked against the baselines alone')
    missed = [row for row in rows if near_best_rows([row], GUARD_LABEL)[0] == 0]
    put('guard_missed_count', len(missed), '', 'cases in which the guarded (36) is not near '
        'the best')
    put('guard_missed_cases', [row['case'] for row in missed], '', 'those cases')
    put('guard_missed_score', [next(r['value'] for r in row['runs']
                                    if r['controller'] == GUARD_LABEL) for row in missed],
        'N', "the guarded (36)'s score value there")
    put('guard_missed_best_score', [row['runs'][0]['value'] for row in missed], 'N',
        "the best's score value there")


def _steps(idx, put):
    for tag in idx.tags():
        runs = idx.metrics[tag]
        best = idx.ranked_baselines(tag)[0]
        put(f'eq36_steady_rms_{tag}', runs['eq36']['steady_rms_max'], 'N',
            f'(36): worst steady RMS error over the plateaus, {tag}')
        put(f'guard_steady_rms_{tag}', runs['guard']['steady_rms_max'], 'N',
            f'the guarded (36): worst steady RMS error, {tag}')
        put(f'best_baseline_{tag}', idx.labels[best], '', f'the best baseline by the score, {tag}')
        put(f'best_baseline_steady_rms_{tag}', runs[best]['steady_rms_max'], 'N',
            f'its worst steady RMS error, {tag}')
    for tag in idx.tags('E3'):
        runs = idx.metrics[tag]
        kept = [k for k, m in runs.items()
                if m['contact_losses'] == 0 and math.isfinite(m['first_contact'])]
        put(f'eq13_contact_losses_{tag}', runs['eq13']['contact_losses'], '',
            f'contact losses of (13) alone, {tag}')
        put(f'plateaus_{tag}', len(runs['eq36']['plateaus']), '', f'plateaus of {tag}')
        for role in ('eq36', 'guard'):
            put(f'{role}_first_overshoot_{tag}', runs[role]['first_overshoot_pct'], '%',
                f'{idx.labels[role]}: overshoot at the first impact, {tag}')
            put(f'{role}_plateaus_settled_{tag}', _settled(runs[role]), '',
                f'{idx.labels[role]}: plateaus settled, {tag}')
            put(f'{role}_first_contact_{tag}', runs[role]['first_contact'], 's',
                f'{idx.labels[role]}: first contact after the start, {tag}')
        put(f'settling_controllers_{tag}', [idx.labels[k] for k, m in runs.items() if _settled(m)],
            '', f'the controllers that settle any plateau, {tag}')
        put(f'baselines_first_contact_{tag}', [runs[b]['first_contact'] for b in idx.baselines],
            's', f'first contact of the baselines after the start, {tag}')
        put(f'first_to_touch_{tag}',
            idx.labels[min(kept, key=lambda k: runs[k]['first_contact'])] if kept else None,
            '', f'the first to touch the block of the controllers that keep contact, {tag}')


def _e3_at(idx, deadtime, put):
    tags = [t for t in idx.tags('E3') if idx.cases[t].scenario.deadtime == deadtime]
    at = f'e3_td_{_tag(deadtime)}'
    envs = ', '.join(idx.cases[t].scenario.plant.environment for t in tags)
    for role in ('eq36', 'guard'):
        put(f'{role}_first_overshoot_{at}', [idx.metrics[t][role]['first_overshoot_pct']
                                             for t in tags], '%',
            f'{idx.labels[role]}: first-impact overshoot, E3 at T_d = {deadtime:g} s ({envs})')
    put(f'eq13_contact_losses_{at}', [idx.metrics[t]['eq13']['contact_losses'] for t in tags],
        '', f'contact losses of (13), E3 at T_d = {deadtime:g} s ({envs})')
    plateaus = [idx.metrics[t]['eq36']['plateaus'] for t in tags]
    put(f'eq36_first_plateau_bias_{at}', [abs(p[0]['steady_bias']) for p in plateaus], 'N',
        f'(36): |steady bias| at the end of the first plateau, T_d = {deadtime:g} s ({envs})')
    put(f'eq36_later_plateaus_bias_{at}', [abs(x['steady_bias']) for p in plateaus
                                           for x in p[1:]], 'N',
        f'(36): |steady bias| of the later plateaus, T_d = {deadtime:g} s ({envs})')
    best = min(((t, idx.ranked_baselines(t)[0]) for t in tags),
               key=lambda tb: score(idx.metrics[tb[0]][tb[1]]))
    put(f'best_baseline_{at}', idx.labels[best[1]], '',
        f'the best baseline of E3 at T_d = {deadtime:g} s over {envs}')
    put(f'best_baseline_environment_{at}', idx.cases[best[0]].scenario.plant.environment, '',
        'where it is')
    put(f'best_baseline_steady_rms_{at}', idx.metrics[best[0]][best[1]]['steady_rms_max'], 'N',
        'its worst steady RMS error')


def _sweeps(idx, put):
    sweeps = idx.tags('deadtime_sweep') + idx.tags('stiffness_sweep')
    if not sweeps:
        return
    values = [idx.metrics[t]['eq36']['steady_rms_max'] for t in sweeps]
    put('eq36_steady_rms_sweeps_min', min(values), 'N', '(36): the smallest worst steady RMS '
        'error over both sweeps and environments')
    put('eq36_steady_rms_sweeps_max', max(values), 'N', 'and the largest')
    for env in dict.fromkeys(idx.cases[t].scenario.plant.environment for t in sweeps):
        mine = [t for t in sweeps if idx.cases[t].scenario.plant.environment == env]
        put(f'guard_steady_rms_sweeps_{env}', [idx.metrics[t]['guard']['steady_rms_max']
                                               for t in mine], 'N',
            f'the guarded (36): worst steady RMS error, every sweep point on {env}')
        halved = [t for t in mine if idx.cases[t].ratio == HALVED]
        if halved:
            put(f'eq36_steady_rms_halved_{env}', [idx.metrics[t]['eq36']['steady_rms_max']
                                                  for t in halved], 'N',
                f'(36): worst steady RMS error, T^_d/T_d and K^_r/K_r = {HALVED:g} on {env}')
            put(f'best_baseline_steady_rms_halved_{env}',
                [idx.metrics[t][idx.ranked_baselines(t)[0]]['steady_rms_max'] for t in halved],
                'N', f'the best baseline there, same cases on {env}')
    # The over-estimates: the largest ratio of each sweep, on every environment.
    over = [t for g in ('deadtime_sweep', 'stiffness_sweep') for t in idx.tags(g)
            if idx.cases[t].ratio == max(idx.cases[u].ratio for u in idx.tags(g))]
    put('over_estimate_cases', over, '', 'the largest ratio of each sweep, every environment')
    put('baselines_steady_rms_over_estimates',
        [idx.metrics[t][b]['steady_rms_max'] for t in over for b in idx.baselines], 'N',
        "the baselines' worst steady RMS errors in those cases")
    put('eq36_beats_baselines_over_estimates',
        sum(1 for t in over if idx.metrics[t]['eq36']['contact_losses'] == 0
            and score(idx.metrics[t]['eq36']) < score(idx.metrics[t][idx.ranked_baselines(t)[0]])),
        '', 'of those cases, how many (36) wins against every baseline without contact loss')


def _chirp(idx, put):
    for key, m in idx.metrics.get('chirp', {}).items():
        label = idx.labels[key]
        put(f'{key}_tracking_rms_chirp', m['tracking_rms'], 'N',
            f'{label}: RMS of f - f_d from the chirp start')
        for f in CHIRP_FREQUENCIES:
            put(f'{key}_gain_{_tag(f)}hz_chirp', _gain(m, f), '',
                f'{label}: chirp gain |F|/|F_d| of the cycle nearest {f:g} Hz')
        put(f'{key}_contact_losses_chirp', m['contact_losses'], '',
            f'{label}: contact losses in the chirp')


def _baselines(idx, put):
    steps = idx.tags()
    put('smith_proxy_large_bx_first_overshoot',
        [idx.metrics[t][b]['first_overshoot_pct'] for t in steps
         for b in ('smith', 'proxy_large_bx')], '%',
        'first-impact overshoot of Smith and large B_x, every steps case')
    # T_d = T^_d = 0.3 s on each environment: E3 where it has the case, else the deadtime
    # sweep's exact estimate (same deadtimes, the sweep's shorter profile).
    exact = []
    for env in dict.fromkeys(idx.cases[t].scenario.plant.environment for t in steps):
        e3 = [t for t in idx.tags('E3', env) if idx.cases[t].scenario.deadtime == 0.3]
        exact += e3 or [t for t in idx.tags('deadtime_sweep', env) if idx.cases[t].ratio == 1.0]
    slow = ('admittance', 'pi')
    put('admittance_pi_steady_rms_td_0p3', [idx.metrics[t][b]['steady_rms_max'] for t in exact
                                            for b in slow], 'N',
        f'admittance and PI: worst steady RMS error at T_d = T^_d = 0.3 s ({", ".join(exact)})')
    put('admittance_pi_first_contact_td_0p3', [idx.metrics[t][b]['first_contact'] for t in exact
                                               for b in slow], 's',
        'admittance and PI: first contact after the start, same cases')
    for t in exact:
        second = idx.ranked_baselines(t)[1]
        put(f'runner_up_baseline_{t}', idx.labels[second], '', f'the second baseline, {t}')
        put(f'runner_up_baseline_steady_rms_{t}', idx.metrics[t][second]['steady_rms_max'], 'N',
            f'its worst steady RMS error, {t}')
    under = [idx.metrics[t][b]['contact_losses'] for t in idx.tags('deadtime_sweep')
             if idx.cases[t].ratio < 1.0 for b in slow]
    put('admittance_pi_underestimate_runs', len(under), '',
        'runs of admittance and PI with T^_d/T_d < 1')
    put('admittance_pi_underestimate_lost_runs', sum(1 for n in under if n), '',
        'of those, the runs that lose contact')
    put('admittance_pi_underestimate_losses', [n for n in under if n], '',
        'contact losses of each of those runs')
    for t in idx.tags('deadtime_sweep'):
        put(f'smith_steady_rms_{t}', idx.metrics[t]['smith']['steady_rms_max'], 'N',
            f'Smith: worst steady RMS error, {t}')
        put(f'smith_oscillation_{t}', idx.metrics[t]['smith']['oscillation_max'], 'N',
            f'Smith: worst oscillation (half the peak-to-peak force), {t}')


def _verdict_block(values):
    return '\n'.join(verdict_lines(values['ranking'], values['controllers']))


#: The blocks of the docs rendered from this study's results (``tools.docs``).
DOC_BLOCKS = {'compare-verdict': ('compare', _verdict_block)}
