"""
Comparison of the paper's controller with the baselines on E3-E5 and on estimate errors.

``experiments compare --out DIR [--quick]`` (``hydro_force_control.tools.experiments``) runs every
controller of ``config/compare.yaml`` on:

- E3: rubber at ``T_d = 0.3`` and ``0.6`` s, steel at 0.6 s, ``T^_d = T_d``, the paper's
  ``K^_r = 5e5`` on both environments;
- the deadtime-estimate sweep ``T^_d / T_d`` in 0.5 .. 1.5 at ``T_d = 0.3`` s and the
  stiffness-estimate sweep ``K^_r / K_r`` in 0.5 .. 2 (``K_r`` from the plant preset), on rubber
  and steel, with a shorter step profile;
- E5(b): the chirp at ``T_d = T^_d = 0.6`` s, one run per controller.

Every baseline re-tunes itself from ``T^_d`` and ``K^_r`` by its rule (``baselines``). The runs
go to worker processes like ``experiments.run_experiment``; progress is printed on stderr.
``DIR/report.md`` gets the tables (settling, steady error, oscillation, contact losses), a
verdict computed from the numbers, and the PNG plots; ``DIR/metrics.csv`` one row per run.
``--doc PATH`` also rewrites the generated block of ``docs/comparison.md``.
"""

import argparse
from dataclasses import dataclass
import math
import os
from pathlib import Path
import subprocess
import sys
import time
from typing import Optional

from hydro_force_control.algorithms import ALGORITHMS, make_controller
from hydro_force_control.hydraulics import QuasiStaticModel
from hydro_force_control.plotting import pyplot
from hydro_force_control.resources import config_dir
from hydro_force_control.sim.plant import PlantParams
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.study.experiments import Experiment, run_experiment
from hydro_force_control.text import markdown_table
from hydro_force_control.yamlio import load_yaml
import numpy as np

CONFIG_PATH = config_dir() / 'compare.yaml'

#: The paper's controller, the reference of the verdict.
PAPER_LABEL = 'paper (36)'

GROUPS = ('E3', 'deadtime_sweep', 'stiffness_sweep', 'E5b')
GROUP_TITLES = {
    'E3': 'E3: software deadtime, T^_d = T_d',
    'deadtime_sweep': 'Deadtime estimate error T^_d / T_d at T_d = 0.3 s',
    'stiffness_sweep': 'Stiffness estimate error K^_r / K_r at T_d = T^_d = 0.3 s',
    'E5b': 'E5(b): chirp, T_d = T^_d = 0.6 s',
}
DOC_BEGIN = '<!-- BEGIN GENERATED: python -m hydro_force_control.tools.experiments compare -->'
DOC_END = '<!-- END GENERATED -->'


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
    spec = load_yaml(path)
    quick_spec = spec.pop('quick', {}) or {}
    if quick:
        spec.update(quick_spec)
    for key in ('controllers', 'base', 'e3', 'sweep_profile', 'deadtime_sweep',
                'stiffness_sweep', 'chirp'):
        if key not in spec:
            raise ValueError(f'{path}: missing key {key!r}')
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


def _scenario(config, controller, name, environment, deadtime, estimated_deadtime,
              estimated_stiffness=None, extra=None):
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
            cases.append(Case('E3', row['label'], c['label'], _scenario(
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
                    cases.append(Case(group, env, c['label'], _scenario(
                        config, c, f"{group} {env} x{ratio:g} {c['label']}", env, td, est_td,
                        est_k, profile), ratio))
        chirp = config['chirp']
        cases.append(Case('E5b', chirp['label'], c['label'], _scenario(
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


# ---------------------------------------------------------------- scores and verdict
def score(metrics, chirp=False):
    """
    Return the sort key of a run (smaller is better).

    A run that loses contact after first touching ranks below every run that does not; then
    the worst steady RMS error over the plateaus (steps) or the tracking RMS error (chirp).
    """
    value = metrics['tracking_rms'] if chirp else metrics.get('steady_rms_max', math.inf)
    if value is None or not math.isfinite(value):
        value = math.inf
    return (metrics['contact_losses'] > 0, value)


def _case_ids(results):
    ids = []
    for case, _ in results.values():
        cid = (case.group, case.case, case.ratio)
        if cid not in ids:
            ids.append(cid)
    return ids


def _case_name(cid):
    group, case, ratio = cid
    if group == 'deadtime_sweep':
        return f'{case} T^_d/T_d={ratio:g}'
    if group == 'stiffness_sweep':
        return f'{case} K^_r/K_r={ratio:g}'
    return case if group == 'E3' else 'E5(b) chirp'


def _runs_of(results, cid):
    return [(case, r) for case, r in results.values()
            if (case.group, case.case, case.ratio) == cid]


#: "Within 5 % of the best": a run's score value at most this much above the best's (and no
#: more contact losses than the best: the score's first key).
NEAR_BEST = 0.05


def near_best(winners, label):
    """
    Return ``(count, misses)``: in how many cases of ``winners`` ``label`` is near the best.

    ``winners`` is :func:`verdict`'s list of ``(case id, ranked runs)``. Near: the same first
    score key as the best (contact losses or not) and a value at most :data:`NEAR_BEST` above
    the best's. ``misses`` names the other cases with both values.
    """
    count, misses = 0, []
    for cid, ranked in winners:
        chirp = cid[0] == 'E5b'
        best = score(ranked[0][1].metrics, chirp)
        mine = next((score(r.metrics, chirp) for c, r in ranked if c.controller == label), None)
        if mine is None:
            continue
        if mine[0] == best[0] and mine[1] <= best[1] * (1.0 + NEAR_BEST):
            count += 1
        else:
            misses.append(f'{_case_name(cid)}: {mine[1]:.1f} N against '
                          f'`{ranked[0][0].controller}` {best[1]:.1f} N')
    return count, misses


def verdict(results):
    """
    Return the per-case winners and the markdown lines of the verdict.

    For every case the controllers are ranked by :func:`score`; the lines list where the paper's
    controller (36) is best and where a baseline beats it, with the numbers.
    """
    winners = []
    for cid in _case_ids(results):
        runs = _runs_of(results, cid)
        chirp = cid[0] == 'E5b'
        ranked = sorted(runs, key=lambda cr: score(cr[1].metrics, chirp))
        winners.append((cid, ranked))
    lines = []
    paper_best = [w for w in winners if w[1][0][0].controller == PAPER_LABEL]
    lines.append(f'- `{PAPER_LABEL}` is best in {len(paper_best)} of {len(winners)} cases.')
    # Its extensions (labels 'paper (36) + ...') aside: the paper's law against the baselines.
    plain = sum(1 for _, ranked in winners
                if [c for c, _ in ranked if not c.controller.startswith(PAPER_LABEL + ' +')][0]
                .controller == PAPER_LABEL)
    if plain != len(paper_best):
        lines.append(f'- Without its extensions in the ranking, `{PAPER_LABEL}` is best in '
                     f'{plain} of {len(winners)} cases.')
    score_name = {True: 'tracking RMS', False: 'steady RMS'}

    def fmt(cid, r):
        chirp = cid[0] == 'E5b'
        m = r.metrics
        value = m['tracking_rms'] if chirp else m.get('steady_rms_max', math.nan)
        return f"{score_name[chirp]} {value:.1f} N, {m['contact_losses']} contact losses"

    wins = [f'{_case_name(cid)} ({fmt(cid, ranked[0][1])}; runner-up '
            f'`{ranked[1][0].controller}`: {fmt(cid, ranked[1][1])})'
            for cid, ranked in paper_best if len(ranked) > 1]
    if wins:
        lines.append('- Stabilizer wins: ' + '; '.join(wins) + '.')
    for label in [c for c in dict.fromkeys(c.controller for c, _ in results.values())
                  if c.startswith('paper (36)')]:
        near, misses = near_best(winners, label)
        # The cases it misses, named while they are few.
        listed = f" (not in: {'; '.join(misses)})" if 0 < len(misses) <= 6 else ''
        lines.append(f'- `{label}` is best or within {100 * NEAR_BEST:.0f} % of the best in '
                     f'{near} of {len(winners)} cases{listed}.')
    losses = []
    for cid, ranked in winners:
        # Where a baseline beats (36); the paper's own variants are counted above.
        if ranked[0][0].controller.startswith('paper'):
            continue
        paper = [r for c, r in ranked if c.controller == PAPER_LABEL]
        if not paper:
            continue
        losses.append(f'{_case_name(cid)}: `{ranked[0][0].controller}` '
                      f'({fmt(cid, ranked[0][1])}) vs `{PAPER_LABEL}` ({fmt(cid, paper[0])})')
    if losses:
        lines.append('- A baseline wins: ' + '; '.join(losses) + '.')
    tally = {}
    for _, ranked in winners:
        tally[ranked[0][0].controller] = tally.get(ranked[0][0].controller, 0) + 1
    ordered = sorted(tally.items(), key=lambda kv: -kv[1])
    lines.append('- Cases won: ' + ', '.join(f'`{k}` {v}' for k, v in ordered) + '.')
    return winners, lines


# ---------------------------------------------------------------- tables
def _num(value, fmt='{:.1f}', nan='-'):
    if value is None:
        return '-'
    if isinstance(value, float) and not math.isfinite(value):
        return nan
    return fmt.format(value)


STEP_COLUMNS = (
    ('settling_time_max', 'settle max (s)', '{:.2f}', 'never'),
    ('plateaus_settled', 'plateaus settled', '{}', '-'),
    ('overshoot_max_pct', 'overshoot max (%)', '{:.0f}', '-'),
    ('steady_rms_max', 'steady RMS max (N)', '{:.1f}', '-'),
    ('steady_bias_max_abs', '|bias| max (N)', '{:.1f}', '-'),
    ('oscillation_max', 'oscillation (N)', '{:.1f}', '-'),
    ('contact_losses', 'contact losses', '{:d}', '-'),
    ('first_contact', 'first contact (s)', '{:.2f}', 'never'),
    ('max_abs_velocity', 'max abs v (mm/s)', '{:.1f}', '-'),
)


def case_table(runs):
    """Return a markdown table of the step metrics, one row per controller."""
    head = ['controller'] + [title for _, title, _, _ in STEP_COLUMNS]
    rows = []
    for case, r in runs:
        cells = [case.controller]
        for key, _, fmt, nan in STEP_COLUMNS:
            value = r.metrics.get(key)
            if key == 'max_abs_velocity' and value is not None:
                value = 1e3 * value
            cells.append(_num(value, fmt, nan))
        rows.append(cells)
    return markdown_table(head, rows)


def sweep_table(results, group, env):
    """Return a markdown table, controllers x ratios, of RMS / oscillation / settled / losses."""
    runs = [(c, r) for c, r in results.values() if c.group == group and c.case == env]
    ratios = sorted({c.ratio for c, _ in runs})
    controllers = list(dict.fromkeys(c.controller for c, _ in runs))
    name = 'T^_d/T_d' if group == 'deadtime_sweep' else 'K^_r/K_r'
    head = [f'controller \\ {name}'] + [f'{x:g}' for x in ratios]
    rows = []
    for ctrl in controllers:
        cells = [ctrl]
        for x in ratios:
            m = next(r.metrics for c, r in runs if c.controller == ctrl and c.ratio == x)
            cells.append(f"{_num(m['steady_rms_max'])} / {_num(m['oscillation_max'])} / "
                         f"{m['plateaus_settled'] or '-'} / {m['contact_losses']}")
        rows.append(cells)
    return markdown_table(head, rows)


def chirp_table(runs):
    """Return a markdown table of the chirp: tracking error, gains and phase per controller."""
    head = ['controller', 'tracking RMS (N)', 'gain 0.125 Hz', 'gain 0.25 Hz', 'gain 0.4 Hz',
            'phase 0.4 Hz (deg)', 'contact losses', 'max abs v (mm/s)']
    rows = []
    for case, r in runs:
        m = r.metrics
        cells = [case.controller, _num(m['tracking_rms'])]
        cycles = m.get('chirp') or []
        for freq in (0.125, 0.25, 0.4):
            if cycles:
                c = min(cycles, key=lambda c: abs(c['frequency'] - freq))
                cells.append(f"{c['gain']:.2f}")
            else:
                cells.append('-')
        cells.append(f"{cycles[-1]['phase_deg']:.0f}" if cycles else '-')
        cells += [str(m['contact_losses']), _num(1e3 * m['max_abs_velocity'])]
        rows.append(cells)
    return markdown_table(head, rows)


def tuning_table(config):
    """Return a markdown table of what each tuning rule gives at T^_d = 0.3 and 0.6 s (rubber)."""
    rows = []
    for c in config['controllers']:
        cells = [c['label']]
        for td in (0.3, 0.6):
            sc = _scenario(config, c, 'tuning', 'rubber', td, td)
            ctrl = make_controller(sc.algorithm, sc.controller, QuasiStaticModel(sc.actuator),
                                   dict(sc.algorithm_options))
            tuning = getattr(ctrl, 'tuning', None)
            if tuning is None:
                p = sc.controller
                tuning = {'proxy_viscosity': p.proxy_viscosity,
                          'window_samples': p.window_length if p.stabilizer_enabled else 0}
            cells.append(', '.join(f'{k} = {v:.3g}' for k, v in tuning.items()))
        rows.append(cells)
    return markdown_table(('controller', 'T^_d = 0.3 s, K^_r = 5e5', 'T^_d = 0.6 s, K^_r = 5e5'),
                          rows)


def _git_revision():
    try:
        out = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], capture_output=True,
                             text=True, timeout=5, cwd=Path(__file__).resolve().parent)
        return out.stdout.strip() or 'unknown'
    except (OSError, subprocess.SubprocessError):
        return 'unknown'


#: The figure (``study.figures``) that holds the verdict lines in the generated block, so that
#: this command and ``make docs`` write the same text (the revision line is this command's).
DOC_FIGURE = 'compare_verdict'


def summary_lines(results):
    """Return the generated block: the verdict and the headline numbers (for report and doc)."""
    _, lines = verdict(results)
    return [f'Generated by `experiments compare` at revision '
            f'`{_git_revision()}` on the `paper_lab` preset; {len(results)} runs.', '',
            f'<!-- fig:{DOC_FIGURE} -->' + '\n'.join(lines) + '<!-- /fig -->']


def _gap():
    plant = PlantParams.preset('paper_lab')
    return plant.contact_position - plant.initial_position


def write_report(out_dir, config, results, wall_time, plots):
    """Write ``report.md`` (tables, verdict, plots) and ``metrics.csv`` into ``out_dir``."""
    out_dir = Path(out_dir)
    lines = ['# Controller comparison', '',
             'Every controller of `config/compare.yaml` on the `paper_lab` plant preset (one '
             "preset for all runs). `T_d` is the software deadtime on top of the rig's own "
             '~0.03 s; every baseline re-tunes itself from `T^_d` and `K^_r` by its documented '
             'rule (`hydro_force_control/baselines.py`).',
             'Metrics per `hydro_force_control/study/metrics.py`: settling into max(5 % of the '
             'step, 10 N) and staying there; steady values over the last 2 s of each plateau; '
             '"oscillation" is half the peak-to-peak force there; a contact loss is the rod '
             'leaving the block after its first contact. The first plateau includes the '
             f'{1e3 * _gap():.1f} mm approach to the block.', '',
             f'Total wall time: {wall_time:.1f} s.', '',
             '## Verdict', '', *summary_lines(results), '',
             'Score: a run with contact losses ranks below any run without; then the worst '
             'steady RMS error over the plateaus (steps) or the RMS of `f - f_d` (chirp).', '',
             '## Tuning applied', '', tuning_table(config), '']
    ids = _case_ids(results)
    lines += [f"## {GROUP_TITLES['E3']}", '']
    for cid in [c for c in ids if c[0] == 'E3']:
        lines += [f'### {cid[1]}', '', case_table(_runs_of(results, cid)), '']
    lines += [f'![E3]({plots["E3"]})', '']
    for group in ('deadtime_sweep', 'stiffness_sweep'):
        envs = list(dict.fromkeys(c[1] for c in ids if c[0] == group))
        lines += [f'## {GROUP_TITLES[group]}', '',
                  'Cells: steady RMS max (N) / oscillation (N) / plateaus settled / contact '
                  'losses.',
                  '']
        for env in envs:
            lines += [f'### {env}', '', sweep_table(results, group, env), '']
        lines += [f'![{group}]({plots[group]})', '']
    lines += [f"## {GROUP_TITLES['E5b']}", '']
    for cid in [c for c in ids if c[0] == 'E5b']:
        lines += [chirp_table(_runs_of(results, cid)), '']
    lines += [f'![E5b]({plots["E5b"]})', '']
    (out_dir / 'report.md').write_text('\n'.join(lines))
    keys = ['settling_time_max', 'overshoot_max_pct', 'steady_rms_max', 'steady_bias_max_abs',
            'oscillation_max', 'contact_losses', 'first_contact', 'tracking_rms',
            'max_abs_velocity', 'relief_fraction', 'stabilizer_active_fraction']
    rows = ['group,case,ratio,controller,' + ','.join(keys)]
    for case, r in results.values():
        values = [r.metrics.get(k, math.nan) for k in keys]
        rows.append(','.join([case.group, case.case, '' if case.ratio is None else
                              f'{case.ratio:g}', case.controller]
                             + ['nan' if v is None else f'{v:.6g}' for v in values]))
    (out_dir / 'metrics.csv').write_text('\n'.join(rows) + '\n')


def update_doc(path, results):
    """Replace the generated block of a markdown file (between DOC_BEGIN and DOC_END)."""
    path = Path(path)
    text = path.read_text()
    if DOC_BEGIN not in text or DOC_END not in text:
        raise ValueError(f'{path}: no generated block ({DOC_BEGIN} ... {DOC_END})')
    head, rest = text.split(DOC_BEGIN, 1)
    _, tail = rest.split(DOC_END, 1)
    block = '\n'.join(summary_lines(results))
    path.write_text(f'{head}{DOC_BEGIN}\n{block}\n{DOC_END}{tail}')


# ---------------------------------------------------------------- plots
def plot_e3(results, path):
    """Force and position of every controller in each E3 case (one column per case)."""
    plt = pyplot()
    ids = [c for c in _case_ids(results) if c[0] == 'E3']
    fig, axes = plt.subplots(2, len(ids), figsize=(5.0 * len(ids) + 1, 6.0), squeeze=False,
                             sharex='col')
    for col, cid in enumerate(ids):
        runs = _runs_of(results, cid)
        for case, r in runs:
            tr = r.trace
            axes[0, col].plot(tr.t, tr.f, lw=0.8, label=case.controller)
            axes[1, col].plot(tr.t, 1e3 * tr.position, lw=0.8)
        tr = runs[0][1].trace
        axes[0, col].plot(tr.t, tr.f_d, 'k--', lw=0.8, label='f_d')
        axes[1, col].axhline(1e3 * runs[0][1].scenario.plant.contact_position, color='0.6',
                             lw=0.6)
        axes[0, col].set_title(cid[1], fontsize=9)
        axes[0, col].set_ylabel('force f (N)')
        axes[0, col].set_ylim(-100.0, 1700.0)
        axes[1, col].set_ylabel('position (mm)')
        axes[1, col].set_xlabel('t (s)')
        axes[0, col].legend(fontsize=6, loc='upper left', ncol=2)
    fig.suptitle(GROUP_TITLES['E3'], fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _fraction(text):
    if not text:
        return math.nan
    a, b = text.split('/')
    return int(a) / int(b)


def plot_sweep(results, group, path):
    """Metrics against the swept ratio, one line per controller, one column per environment."""
    plt = pyplot()
    runs = [(c, r) for c, r in results.values() if c.group == group]
    envs = list(dict.fromkeys(c.case for c, _ in runs))
    controllers = list(dict.fromkeys(c.controller for c, _ in runs))
    panels = (('steady_rms_max', 'steady RMS max (N)', True),
              ('oscillation_max', 'oscillation (N)', True),
              ('settled_fraction', 'fraction of plateaus settled', False),
              ('contact_losses', 'contact losses', False))
    fig, axes = plt.subplots(len(panels), len(envs), figsize=(5.0 * len(envs) + 1, 9.0),
                             squeeze=False, sharex=True)
    for col, env in enumerate(envs):
        for ctrl in controllers:
            pts = sorted((c.ratio, r.metrics) for c, r in runs
                         if c.case == env and c.controller == ctrl)
            x = [p[0] for p in pts]
            for row, (key, label, log) in enumerate(panels):
                y = [p[1].get(key, math.nan) for p in pts]
                if key == 'settled_fraction':
                    y = [_fraction(p[1].get('plateaus_settled')) for p in pts]
                axes[row, col].plot(x, y, 'o-', ms=3, lw=1, label=ctrl)
                axes[row, col].set_ylabel(label, fontsize=8)
                if log:
                    axes[row, col].set_yscale('log')
        axes[0, col].set_title(env, fontsize=9)
        axes[-1, col].set_xlabel('T^_d / T_d' if group == 'deadtime_sweep' else 'K^_r / K_r')
        axes[0, col].legend(fontsize=6)
    fig.suptitle(GROUP_TITLES[group], fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_chirp(results, path):
    """Chirp: the last cycles of the force, and gain and phase per cycle for every controller."""
    plt = pyplot()
    runs = [(c, r) for c, r in results.values() if c.group == 'E5b']
    fig, axes = plt.subplots(3, 1, figsize=(9.0, 9.0), squeeze=False)
    ax_f, ax_g, ax_p = axes[0, 0], axes[1, 0], axes[2, 0]
    t_end = runs[0][1].scenario.target.end
    for case, r in runs:
        tr = r.trace
        mask = tr.t >= max(t_end - 12.0, 0.0)
        ax_f.plot(tr.t[mask], tr.f[mask], lw=0.8, label=case.controller)
        cycles = r.metrics.get('chirp') or []
        ax_g.plot([c['frequency'] for c in cycles], [c['gain'] for c in cycles], 'o-', ms=2,
                  lw=0.8, label=case.controller)
        ax_p.plot([c['frequency'] for c in cycles], [c['phase_deg'] for c in cycles], 'o-',
                  ms=2, lw=0.8, label=case.controller)
    tr = runs[0][1].trace
    mask = tr.t >= max(t_end - 12.0, 0.0)
    ax_f.plot(tr.t[mask], tr.f_d[mask], 'k--', lw=0.8, label='f_d')
    ax_f.set_xlabel('t (s)')
    ax_f.set_ylabel('force f (N)')
    ax_f.set_title('last 12 s of the chirp', fontsize=9)
    ax_f.legend(fontsize=6, ncol=4)
    ax_g.set_ylabel('gain |F| / |F_d|')
    ax_g.axhline(1.0, color='0.6', lw=0.6)
    ax_g.set_ylim(0.0, 2.0)
    ax_p.set_ylabel('phase (deg)')
    ax_p.set_xlabel('frequency (Hz)')
    ax_g.legend(fontsize=6)
    fig.suptitle(GROUP_TITLES['E5b'], fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_plots(out_dir, results):
    """Write the four PNGs and return ``{group: file name}``."""
    out_dir = Path(out_dir)
    names = {g: f'compare_{g}.png' for g in GROUPS}
    plot_e3(results, out_dir / names['E3'])
    plot_sweep(results, 'deadtime_sweep', out_dir / names['deadtime_sweep'])
    plot_sweep(results, 'stiffness_sweep', out_dir / names['stiffness_sweep'])
    plot_chirp(results, out_dir / names['E5b'])
    return names


# ---------------------------------------------------------------- command line
def compare(out_dir, quick=False, jobs=2, controllers=None, config_path=CONFIG_PATH,
            progress=None, doc=None):
    """Run the comparison, write the report, plots and CSV into ``out_dir``; return results."""
    config = load_config(config_path, quick=quick)
    cases = build_cases(config, controllers)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = run_cases(cases, jobs=jobs, progress=progress)
    plots = write_plots(out, results)
    write_report(out, config, results, time.perf_counter() - t0, plots)
    if doc is not None:
        update_doc(doc, results)
    return results


def main(argv=None):
    """Run ``compare``; return 0, or 2 with a one-line error on bad input."""
    parser = argparse.ArgumentParser(
        prog='experiments compare',
        description='Compare the paper controller with the baselines (E3-E5, estimate sweeps).')
    parser.add_argument('--out', default='out/compare', help='output directory')
    parser.add_argument('--quick', action='store_true',
                        help="reduced set (the config's quick section), for tests")
    parser.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1),
                        help='worker processes (default: up to 2)')
    parser.add_argument('--controllers', nargs='+', default=None,
                        help='controller labels to run (default: all of the config)')
    parser.add_argument('--config', default=str(CONFIG_PATH), help='comparison file (YAML)')
    parser.add_argument('--doc', default=None,
                        help='markdown file whose generated block to rewrite '
                        '(e.g. docs/comparison.md)')
    args = parser.parse_args(argv)
    if args.jobs < 1:
        print(f'compare: error: --jobs must be >= 1, got {args.jobs}', file=sys.stderr)
        return 2

    def progress(done, total, case, result):
        print(f'[compare {done}/{total}] {case.key}: {result.scenario.duration:.0f} s simulated '
              f'in {result.wall_time:.1f} s', file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    try:
        results = compare(args.out, quick=args.quick, jobs=args.jobs,
                          controllers=args.controllers, config_path=args.config,
                          progress=progress, doc=args.doc)
    except (ValueError, OSError) as exc:
        print(f'compare: error: {exc}', file=sys.stderr)
        return 2
    print('\n'.join(verdict(results)[1]))
    print(f'\nwrote {Path(args.out) / "report.md"} ({len(results)} runs) in '
          f'{time.perf_counter() - t0:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
