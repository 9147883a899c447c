"""
The first-contact study: the first impact, the approach cost and the online estimates.

``python -m hydro_force_control.tools.experiments first-contact --out DIR [--quick]
[--doc docs/first-contact.md]`` runs every controller of ``config/first_contact.yaml`` on
``T_d x environment x first target x approach gap`` (one step from 0 N at ``start_time``, held
to the end), and the recommended controller (the first-contact guard with both estimates) again
with wrong priors (``K^_r`` and ``T^_d`` times the factors of ``priors``). Per run it measures
the first-impact peak ``max f / f_d``, contact losses, the time to 90 % of the target, the
settling time and the steady error (RMS over the last ``STEADY_WINDOW``), the share of the
approach spent in the retreat branch of (36c), and the estimates' errors and convergence
times. It writes
``DIR/report.md`` (every table), ``DIR/metrics.csv`` (one row per run), the PNG plots, and with
``--doc`` the generated block of the study's markdown page. Runs go to at most ``--jobs``
worker processes (default 2) at a lower priority (``nice``).

The goals (docs/first-contact.md) are evaluated by :func:`goals` from the numbers; nothing
here is tuned per case.
"""

import argparse
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
import math
import os
from pathlib import Path
import sys
import time
from typing import Optional, Tuple

from hydro_force_control.plotting import pyplot
from hydro_force_control.resources import config_dir
from hydro_force_control.sim.plant import PlantParams, PRESETS
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.sim.simulation import simulate
from hydro_force_control.study.metrics import contact_losses, plateau_metrics
from hydro_force_control.text import markdown_table, one_of
from hydro_force_control.yamlio import load_yaml
import numpy as np

CONFIG_PATH = config_dir() / 'first_contact.yaml'
DOC_BEGIN = ('<!-- BEGIN GENERATED: python -m hydro_force_control.tools.experiments '
             'first-contact -->')
DOC_END = '<!-- END GENERATED -->'
#: The figure (``study.figures``) the generated block holds.
DOC_FIGURE = 'first_contact_block'

#: The goals' thresholds (docs/first-contact.md).
PEAK_LIMIT = 1.2             # first-impact peak / f_d
T09_RATIO_LIMIT = 1.5        # time to 0.9 f_d against the reference (eq. 36)
ESTIMATE_TOLERANCE = 0.15    # relative error of an estimate
STIFFNESS_WITHIN = 2.0       # s after the first contact
DEADTIME_WITHIN = 3.0        # s after the first motion
STEADY_RATIO_LIMIT = 1.5     # steady error with wrong priors against the true ones
MOTION_COUNTS = 2            # first motion: the encoder moved this many counts
STEADY_WINDOW = 5.0          # s: the steady error is the RMS of f - f_d over the run's end


@dataclass(frozen=True)
class Case:
    """One run: the case, the controller, an optional prior error, and its scenario."""

    deadtime: float
    environment: str
    target: float
    gap: float
    controller: str
    scenario: Scenario
    prior: Optional[Tuple[str, float]] = None   # ('stiffness' | 'deadtime', factor)

    @property
    def case_id(self):
        """Return the case without the controller and prior (a table row)."""
        return (self.deadtime, self.environment, self.target, self.gap)

    @property
    def key(self):
        """Return a unique, readable id of the run."""
        prior = '' if self.prior is None else f' | {prior_name(self.prior)}'
        return f'{case_name(self.case_id)} | {self.controller}{prior}'


def case_name(case_id):
    """Return ``'T_d=0.3 rubber 200 N gap 0.2 mm'`` for a case id."""
    td, env, fd, gap = case_id
    return f'T_d={td:g} {env} {fd:g} N gap {1e3 * gap:g} mm'


def prior_name(prior):
    """Return ``'K^_r x4'`` or ``'T^_d x0.5'`` for a prior error."""
    name, factor = prior
    return f"{'K^_r' if name == 'stiffness' else 'T^_d'} x{factor:g}"


def total_deadtime(scenario):
    """
    Return the loop's whole deadtime (s): software + transport delay + the spool's lag.

    The spool is a second-order lag; its delay at low frequency (group delay) is
    ``2 zeta / omega_n`` (11 ms for 20 Hz, 0.7).
    """
    p = scenario.plant
    lag = 2.0 * p.spool_damping / (2.0 * math.pi * p.spool_natural_frequency)
    return scenario.deadtime + p.transport_delay + lag


def time_floor(scenario):
    """
    Return the shortest time to 0.9 f_d (s after the start) with a peak of at most 1.2 f_d.

    Nothing moves for one deadtime ``T_tot``; an impact at speed ``v`` is felt ``T_tot`` late,
    so ``K_r v T_tot <= 1.2 f_d`` bounds the approach speed; the gap then takes
    ``gap K_r T_tot / (1.2 f_d)`` and the rise to 0.9 f_d at that speed ``0.75 T_tot``
    (docs/first-contact.md).
    """
    t = total_deadtime(scenario)
    p = scenario.plant
    f_d = scenario.target.levels[-1]
    gap = max(p.contact_position - p.initial_position, 0.0)
    return t + gap * p.environment_stiffness * t / (PEAK_LIMIT * f_d) + 0.75 * t


# ---------------------------------------------------------------- the set of runs
def load_config(path=CONFIG_PATH, quick=False):
    """Read the study file; with ``quick`` its ``quick`` mapping replaces top-level keys."""
    spec = load_yaml(path)
    quick_spec = spec.pop('quick', {}) or {}
    if quick:
        spec.update(quick_spec)
    for key in ('preset', 'controllers', 'reference', 'recommended', 'base', 'deadtimes',
                'environments', 'targets', 'gaps', 'priors', 'duration'):
        if key not in spec:
            raise ValueError(f'{path}: missing key {key!r}')
    labels = [c.get('label') for c in spec['controllers']]
    if len(set(labels)) != len(labels):
        raise ValueError(f'{path}: controller labels must be unique, got {labels}')
    for key in ('reference', 'recommended'):
        if spec[key] not in labels:
            raise ValueError(f'{path}: {key} {spec[key]!r} is not a controller label')
    return spec


def _duration(config, deadtime, target, gap, stiffness, estimated_deadtime):
    d = config['duration']
    approach = d['approach_factor'] * gap * stiffness * estimated_deadtime / target
    return config['base'].get('start_time', 2.0) + min(
        d['max'], d['settle'] + 3.0 * deadtime + approach)


def _scenario(config, controller, deadtime, environment, target, gap, prior):
    plant = PlantParams.preset(config['preset'], environment=environment)
    k_true = plant.environment_stiffness
    k_hat, td_hat = k_true, deadtime
    if prior is not None:
        if prior[0] == 'stiffness':
            k_hat *= prior[1]
        else:
            td_hat *= prior[1]
    base = config['base']
    start = base.get('start_time', 2.0)
    settings = {**base.get('controller', {}), **controller.get('controller', {}),
                'estimated_stiffness': k_hat, 'estimated_deadtime': td_hat}
    spec = {'name': f'{case_name((deadtime, environment, target, gap))} {controller["label"]}',
            'deadtime': deadtime, 'start_time': start,
            'duration': round(_duration(config, deadtime, target, gap, k_hat, td_hat), 2),
            'plant': {'preset': config['preset'], 'environment': environment,
                      'initial_position': plant.contact_position - gap},
            'controller': settings,
            'target': {'steps': {'levels': [0.0, target], 'times': [0.0, start]}},
            'algorithm': {'name': controller['algorithm'], **controller.get('options', {})}}
    return Scenario.from_dict(spec)


def build_cases(config):
    """Return every :class:`Case` of the study: all controllers, then the prior errors."""
    cases = []
    grid = [(td, env, fd, gap) for td in config['deadtimes'] for env in config['environments']
            for fd in config['targets'] for gap in config['gaps']]
    recommended = next(c for c in config['controllers']
                       if c['label'] == config['recommended'])
    for td, env, fd, gap in grid:
        for c in config['controllers']:
            cases.append(Case(float(td), env, float(fd), float(gap), c['label'],
                              _scenario(config, c, td, env, fd, gap, None)))
        for name in ('stiffness', 'deadtime'):
            for factor in config['priors'].get(name, []):
                prior = (name, float(factor))
                cases.append(Case(float(td), env, float(fd), float(gap), recommended['label'],
                                  _scenario(config, recommended, td, env, fd, gap, prior),
                                  prior))
    return cases


# ---------------------------------------------------------------- one run
def _settled_after(t, ok, t_from):
    """Return the time after ``t_from`` from which ``ok`` holds to the end (nan: never)."""
    after = t >= t_from - 1e-9
    bad = np.nonzero(after & ~ok)[0]
    if len(bad) == 0:
        return 0.0
    if bad[-1] == len(t) - 1:
        return math.nan
    return float(t[bad[-1] + 1] - t_from)


def run_metrics(trace, scenario):
    """Return the study's metrics of one run (SI units; nan where they do not apply)."""
    start = scenario.start_time
    f_d = scenario.target.levels[-1]
    active = trace.active
    t = trace.t
    on = trace.in_contact & active
    k_contact = int(np.argmax(on)) if on.any() else None
    t_contact = float(t[k_contact]) if k_contact is not None else math.nan
    reached = active & (trace.f >= 0.9 * f_d)
    t09 = float(t[np.argmax(reached)] - start) if reached.any() else math.nan
    plateau = plateau_metrics(trace, scenario)
    p = plateau[0] if plateau else None
    moved = active & (np.abs(trace.position - trace.position[np.argmax(active)])
                      > MOTION_COUNTS * scenario.plant.encoder_resolution)
    t_motion = float(t[np.argmax(moved)]) if moved.any() else math.nan
    steady = active & (t >= t[-1] - STEADY_WINDOW + 1e-9)
    err = trace.f[steady] - trace.f_d[steady]
    out = {
        'peak_ratio': float(np.max(trace.f[active]) / f_d) if active.any() else math.nan,
        'contact_losses': contact_losses(trace, scenario),
        'first_contact': t_contact - start,
        'first_motion': t_motion - start,
        't_09': t09,
        'settling': p.settling_time if p else math.nan,
        'steady_rms': float(np.sqrt(np.mean(err ** 2))) if len(err) else math.nan,
        'steady_bias': float(np.mean(err)) if len(err) else math.nan,
        'retreat_share': _retreat_share(trace, scenario, k_contact),
        'floor_t09': time_floor(scenario),
        'duration': scenario.duration,
    }
    c = scenario.controller
    truths = (('k', trace.stiffness_estimate, scenario.plant.environment_stiffness,
               c.estimate_stiffness, t_contact),
              ('td', trace.deadtime_estimate, total_deadtime(scenario), c.estimate_deadtime,
               t_motion))
    for name, x, true, estimated, t_from in truths:
        out[f'{name}_end'] = float(x[-1])
        out[f'{name}_error'] = float(x[-1] / true - 1.0)
        if estimated and math.isfinite(t_from):
            ok = np.abs(x / true - 1.0) <= ESTIMATE_TOLERANCE
            out[f'{name}_converged'] = _settled_after(t, ok, t_from)
        else:
            out[f'{name}_converged'] = math.nan
    return out


def _retreat_share(trace, scenario, k_contact):
    # Share of the approach's active cycles in the retreat branch of (36c), recomputed from the
    # trace with the controller's own sign rule (the plain sign of f, or its hysteresis).
    c = scenario.controller
    if scenario.algorithm != 'paper' or not c.stabilizer_enabled:
        return math.nan
    k0 = int(np.argmax(trace.active))
    k1 = k_contact if k_contact is not None else len(trace)
    if k1 <= k0:
        return math.nan
    f = trace.f[k0:k1]
    if c.first_contact_guard:
        sign = np.empty_like(f)
        s = 1.0
        for i, x in enumerate(f):
            if x > c.force_deadband:
                s = 1.0
            elif x < -c.force_deadband:
                s = -1.0
            sign[i] = s
    else:
        sign = f
    retreat = (trace.V_D[k0:k1] - trace.V_RE[k0:k1]) * sign < 0.0
    return float(np.mean(retreat))


@dataclass
class Result:
    """A run's metrics, wall time and (for the plotted cases) a few trace columns."""

    metrics: dict
    wall_time: float
    series: Optional[dict] = None


PLOT_COLUMNS = ('t', 'f', 'f_d', 'position', 'stiffness_estimate', 'deadtime_estimate')


def _run_case(job):
    scenario, keep = job
    t0 = time.perf_counter()
    trace = simulate(scenario)
    metrics = run_metrics(trace, scenario)
    series = {n: np.asarray(getattr(trace, n), dtype=float) for n in PLOT_COLUMNS} \
        if keep else None
    return Result(metrics, time.perf_counter() - t0, series)


def _lower_priority():
    try:
        os.nice(5)
    except OSError:     # not permitted: run at the normal priority
        pass


def _plotted(case, config):
    # The plots show f_d = the first target, every gap; all estimates with priors.
    return case.target == float(config['targets'][0]) and (
        case.prior is not None or case.controller in PLOTTED_CONTROLLERS)


PLOTTED_CONTROLLERS = ('eq. (36)', 'guard', 'guard + estimation', 'smith')


def run_cases(cases, config, jobs=2, progress=None):
    """
    Simulate every case and return ``{case.key: (case, Result)}`` in the order of ``cases``.

    Longest runs first on ``jobs`` worker processes (at most 2 by default) at a lower priority;
    ``progress(done, total, case, result)`` as runs finish.
    """
    order = sorted(range(len(cases)), key=lambda i: -cases[i].scenario.duration)
    jobs_list = [(cases[i].scenario, _plotted(cases[i], config)) for i in order]
    results = {}
    if jobs > 1 and len(cases) > 1:
        with ProcessPoolExecutor(max_workers=min(jobs, len(cases)),
                                 initializer=_lower_priority) as pool:
            for n, (i, r) in enumerate(zip(order, pool.map(_run_case, jobs_list)), 1):
                results[cases[i].key] = (cases[i], r)
                if progress:
                    progress(n, len(cases), cases[i], r)
    else:
        for n, (i, job) in enumerate(zip(order, jobs_list), 1):
            r = _run_case(job)
            results[cases[i].key] = (cases[i], r)
            if progress:
                progress(n, len(cases), cases[i], r)
    return {c.key: results[c.key] for c in cases}


# ---------------------------------------------------------------- goals
def _nominal(results, controller):
    return {c.case_id: r.metrics for c, r in results.values()
            if c.controller == controller and c.prior is None}


def _fmt(value, fmt='{:.2f}', nan='-'):
    if value is None:
        return '-'
    if isinstance(value, float) and not math.isfinite(value):
        return nan
    return fmt.format(value)


def goals(results, config):
    """
    Return the goals as ``[(name, met, figures)]`` (figures: one line of the measured values).

    A goal without any run to judge it (a reduced study) is reported as not met.
    """
    ref, rec = config['reference'], config['recommended']
    nominal = _nominal(results, rec)
    reference = _nominal(results, ref)
    out = []
    if nominal:
        peaks = {cid: m['peak_ratio'] for cid, m in nominal.items()}
        worst = max(peaks, key=lambda cid: peaks[cid])
        over = sum(1 for v in peaks.values() if not v <= PEAK_LIMIT)
        out.append(('first-impact peak <= 1.2 f_d in every case', over == 0,
                    f'worst {peaks[worst]:.2f} f_d ({case_name(worst)}); {over} of '
                    f'{len(peaks)} cases above'))
        losses = sum(m['contact_losses'] for m in nominal.values())
        out.append(('no contact loss', losses == 0, f'{losses} contact losses in '
                    f'{len(nominal)} cases'))
        ratios = {cid: m['t_09'] / reference[cid]['t_09'] for cid, m in nominal.items()
                  if cid in reference}
        ratios = {cid: (r if math.isfinite(r) else math.inf) for cid, r in ratios.items()}
        if ratios:
            ok = sum(1 for r in ratios.values() if r <= T09_RATIO_LIMIT)
            feasible = {cid for cid in ratios
                        if nominal[cid]['floor_t09'] / reference[cid]['t_09']
                        <= T09_RATIO_LIMIT}
            worst = max(ratios, key=lambda cid: ratios[cid])
            out.append(('time to 0.9 f_d <= 1.5x that of eq. (36)', ok == len(ratios),
                        f'{ok} of {len(ratios)} cases; worst {_fmt(ratios[worst])}x '
                        f'({case_name(worst)}); the physical floor allows it in '
                        f'{len(feasible)} of {len(ratios)}'))
    prior_runs = [(c, r.metrics) for c, r in results.values() if c.prior is not None]
    for name, title, within, key in (
            ('stiffness', 'K^_r within 15 % within 2 s of contact', STIFFNESS_WITHIN, 'k'),
            ('deadtime', 'T^_d within 15 % within 3 s of the first motion', DEADTIME_WITHIN,
             'td')):
        runs = [(c, m) for c, m in prior_runs if c.prior[0] == name]
        if not runs:
            continue
        times = [m[f'{key}_converged'] for _, m in runs]
        times = [t if math.isfinite(t) else math.inf for t in times]
        ok = sum(1 for t in times if t <= within)
        worst_i = int(np.argmax(times))
        c, m = runs[worst_i]
        out.append((f'{title} from priors off', ok == len(runs),
                    f'{ok} of {len(runs)} runs; slowest {_fmt(times[worst_i])} s '
                    f'({case_name(c.case_id)}, {prior_name(c.prior)}; final error '
                    f"{100 * m[f'{key}_error']:+.1f} %)"))
    if prior_runs:
        losses = sum(m['contact_losses'] for _, m in prior_runs)
        out.append(('wrong priors + estimation: no contact loss', losses == 0,
                    f'{losses} contact losses in {len(prior_runs)} runs'))
        ratios = []
        for c, m in prior_runs:
            true = nominal.get(c.case_id)
            if true is None:
                continue
            r = m['steady_rms'] / true['steady_rms']
            ratios.append((r if math.isfinite(r) else math.inf, c))
        if ratios:
            ok = sum(1 for r, _ in ratios if r <= STEADY_RATIO_LIMIT)
            r, c = max(ratios, key=lambda rc: rc[0])
            out.append(('wrong priors + estimation: steady error <= 1.5x that with the true '
                        'values', ok == len(ratios),
                        f'{ok} of {len(ratios)} runs; worst {_fmt(r)}x '
                        f'({case_name(c.case_id)}, {prior_name(c.prior)})'))
    return out


# ---------------------------------------------------------------- tables
def _case_ids(results):
    return list(dict.fromkeys(c.case_id for c, _ in results.values()))


def _controllers(results):
    return list(dict.fromkeys(c.controller for c, _ in results.values() if c.prior is None))


def peak_table(results):
    """Return peak / f_d and contact losses of every controller, one row per case."""
    ctrls = _controllers(results)
    rows = []
    for cid in _case_ids(results):
        cells = [case_name(cid)]
        for ctrl in ctrls:
            m = next((r.metrics for c, r in results.values()
                      if c.case_id == cid and c.controller == ctrl and c.prior is None), None)
            cells.append('-' if m is None else
                         f"{_fmt(m['peak_ratio'])} / {m['contact_losses']}")
        rows.append(cells)
    return markdown_table(['case'] + ctrls, rows)


def timing_table(results, config, controllers):
    """Return approach and accuracy of ``controllers``, one row per case."""
    ref = config['reference']
    rec = config['recommended']
    head = ['case', 'floor t_0.9 (s)']
    for ctrl in controllers:
        head += [f'{ctrl}: contact / t_0.9 / settle (s)', f'{ctrl}: steady RMS (N)']
    head += [f't_0.9 {rec} / {ref}', f'floor / {ref}', f'retreat share {ref} / {rec}']
    rows = []
    for cid in _case_ids(results):
        ms = {c.controller: r.metrics for c, r in results.values()
              if c.case_id == cid and c.prior is None}
        if ref not in ms or rec not in ms:
            continue
        cells = [case_name(cid), _fmt(ms[ref]['floor_t09'])]
        for ctrl in controllers:
            m = ms.get(ctrl)
            if m is None:
                cells += ['-', '-']
                continue
            cells += [f"{_fmt(m['first_contact'], nan='never')} / "
                      f"{_fmt(m['t_09'], nan='never')} / {_fmt(m['settling'], nan='never')}",
                      _fmt(m['steady_rms'], '{:.1f}')]
        cells += [_fmt(ms[rec]['t_09'] / ms[ref]['t_09']),
                  _fmt(ms[rec]['floor_t09'] / ms[ref]['t_09']),
                  f"{_fmt(ms[ref]['retreat_share'], '{:.0%}')} / "
                  f"{_fmt(ms[rec]['retreat_share'], '{:.0%}')}"]
        rows.append(cells)
    return markdown_table(head, rows)


def prior_table(results, config):
    """Return the estimates with wrong priors: one row per case and prior."""
    rec = config['recommended']
    nominal = _nominal(results, rec)
    head = ['case', 'prior', 'K^_r error (end)', 'K^_r within 15 % after contact (s)',
            'T^_d error (end)', 'T^_d within 15 % after motion (s)', 'peak / f_d',
            'contact losses', 'steady RMS (N)', 'steady RMS / true priors']
    rows = []
    for c, r in results.values():
        if c.prior is None:
            continue
        m = r.metrics
        true = nominal.get(c.case_id, {}).get('steady_rms', math.nan)
        rows.append([case_name(c.case_id), prior_name(c.prior),
                     f"{100 * m['k_error']:+.1f} %", _fmt(m['k_converged'], nan='never'),
                     f"{100 * m['td_error']:+.1f} %", _fmt(m['td_converged'], nan='never'),
                     _fmt(m['peak_ratio']), str(m['contact_losses']),
                     _fmt(m['steady_rms'], '{:.1f}'), _fmt(m['steady_rms'] / true)])
    return markdown_table(head, rows)


def estimate_table(results, config):
    """Return the final estimates of the recommended controller (true priors) per case."""
    rec = config['recommended']
    rows = []
    for c, r in results.values():
        if c.prior is not None or c.controller != rec:
            continue
        m = r.metrics
        rows.append([case_name(c.case_id), f"{m['k_end']:.3g} ({100 * m['k_error']:+.1f} %)",
                     f"{m['td_end']:.3f} ({100 * m['td_error']:+.1f} %)"])
    return markdown_table(['case', 'K^_r at the end (N/m)', 'T^_d at the end (s)'], rows)


def goal_lines(results, config):
    """Return the markdown lines of the goals (met / missed, with the figures)."""
    return [f"- {'met' if met else '**missed**'}: {name}: {figures}."
            for name, met, figures in goals(results, config)]


# ---------------------------------------------------------------- plots
def _series(results, cid, controller, prior=None):
    for c, r in results.values():
        if c.case_id == cid and c.controller == controller and c.prior == prior:
            return r.series
    return None


def _save(fig, path):
    plt = pyplot()
    try:
        fig.savefig(path, dpi=90)
    finally:
        plt.close(fig)


def _plain_log_ticks(ax):
    # Tick labels of a log axis as plain numbers (2, 0.5), not mathtext powers (2 x 10^0);
    # of the minor ticks only the 2s, 3s and 5s are labelled, so the labels do not collide.
    from matplotlib.ticker import FuncFormatter

    def minor(value, _):
        if value <= 0.0:
            return ''
        mantissa = round(value / 10.0 ** math.floor(math.log10(value) + 1e-9))
        return f'{value:g}' if mantissa in (2, 3, 5) else ''
    ax.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f'{value:g}'))
    ax.yaxis.set_minor_formatter(FuncFormatter(minor))


def plot_forces(results, config, gap, path):
    """Plot the force of the plotted controllers per (T_d, environment) at one gap."""
    _save(forces_figure(results, config, gap), path)


def forces_figure(results, config, gap):
    """
    Return the figure of :func:`plot_forces` (not saved; the caller closes it).

    All panels share the time and force axes, so the deadtimes and blocks compare at a glance.
    """
    plt = pyplot()
    fd = float(config['targets'][0])
    tds, envs = config['deadtimes'], config['environments']
    fig, axes = plt.subplots(len(tds), len(envs), figsize=(5.0 * len(envs) + 1,
                                                           2.6 * len(tds) + 1),
                             squeeze=False, sharex=True, sharey=True)
    for i, td in enumerate(tds):
        for j, env in enumerate(envs):
            ax = axes[i, j]
            cid = (float(td), env, fd, float(gap))
            for ctrl in PLOTTED_CONTROLLERS:
                s = _series(results, cid, ctrl)
                if s is not None:
                    ax.plot(s['t'], s['f'], lw=0.8, label=ctrl)
            s = next((_series(results, cid, c) for c in PLOTTED_CONTROLLERS
                      if _series(results, cid, c) is not None), None)
            if s is not None:
                ax.plot(s['t'], s['f_d'], 'k--', lw=0.7, label='f_d')
                ax.axhline(PEAK_LIMIT * fd, color='0.6', lw=0.6, ls=':',
                           label=f'{PEAK_LIMIT:g} f_d (peak goal)')
            ax.set_title(case_name(cid), fontsize=8)
            ax.set_ylim(-0.3 * fd, 4.0 * fd)
            ax.tick_params(labelsize=7)
        axes[i, 0].set_ylabel('f (N)', fontsize=8)
    axes[0, 0].legend(fontsize=6, ncol=2)
    for ax in axes[-1]:
        ax.set_xlabel('t (s)', fontsize=8)
    fig.suptitle(f'First impact: f_d = {fd:g} N, gap {1e3 * gap:g} mm '
                 f'(clipped at {4.0 * fd:g} N)', fontsize=10)
    fig.tight_layout()
    return fig


def plot_estimates(results, config, path):
    """Plot ``K^_r / K_r`` and ``T^_d / T_tot`` against time from the wrong priors."""
    _save(estimates_figure(results, config), path)


def estimates_figure(results, config):
    """Return the figure of :func:`plot_estimates` (not saved; the caller closes it)."""
    plt = pyplot()
    rec = config['recommended']
    fd = float(config['targets'][0])
    gap = float(config['gaps'][0])
    envs = config['environments']
    fig, axes = plt.subplots(2, len(envs), figsize=(5.0 * len(envs) + 1, 6.0), squeeze=False,
                             sharex=True)
    for j, env in enumerate(envs):
        k_true = PlantParams.preset(config['preset'], environment=env).environment_stiffness
        for c, r in results.values():
            if c.environment != env or c.target != fd or c.gap != gap or c.prior is None \
                    or r.series is None:
                continue
            s = r.series
            label = f'T_d={c.deadtime:g} {prior_name(c.prior)}'
            axis = axes[0, j] if c.prior[0] == 'stiffness' else axes[1, j]
            if c.prior[0] == 'stiffness':
                axis.plot(s['t'], s['stiffness_estimate'] / k_true, lw=0.8, label=label)
            else:
                axis.plot(s['t'], s['deadtime_estimate'] / total_deadtime(c.scenario), lw=0.8,
                          label=label)
        for i, name in enumerate(('K^_r / K_r', 'T^_d / T_tot')):
            ax = axes[i, j]
            ax.axhspan(1 - ESTIMATE_TOLERANCE, 1 + ESTIMATE_TOLERANCE, color='0.9',
                       label=f'within {ESTIMATE_TOLERANCE:.0%}')
            ax.set_yscale('log')
            _plain_log_ticks(ax)
            ax.set_ylabel(f'{name} (1)', fontsize=8)
            ax.legend(fontsize=6, ncol=2)
            ax.tick_params(labelsize=7)
        axes[0, j].set_title(f'{env}, f_d = {fd:g} N, gap {1e3 * gap:g} mm ({rec})',
                             fontsize=8)
        axes[1, j].set_xlabel('t (s)', fontsize=8)
    fig.suptitle('Online estimates from wrong priors', fontsize=10)
    fig.tight_layout()
    return fig


def plot_summary(results, config, path):
    """Plot peak / f_d of every controller and case, and the time ratio with its floor."""
    _save(summary_figure(results, config), path)


def summary_figure(results, config):
    """Return the figure of :func:`plot_summary` (not saved; the caller closes it)."""
    plt = pyplot()
    ids = _case_ids(results)
    ctrls = _controllers(results)
    fig, axes = plt.subplots(2, 1, figsize=(11.0, 7.0), squeeze=False)
    x = np.arange(len(ids))
    for ctrl in ctrls:
        nominal = _nominal(results, ctrl)
        axes[0, 0].plot(x, [nominal.get(cid, {}).get('peak_ratio', math.nan) for cid in ids],
                        'o', ms=4, label=ctrl)
    axes[0, 0].axhline(PEAK_LIMIT, color='k', lw=0.7, ls='--', label=f'goal {PEAK_LIMIT:g}')
    axes[0, 0].set_yscale('log')
    axes[0, 0].set_ylabel('peak force / f_d (1)')
    axes[0, 0].set_title('first-impact peak per case', fontsize=9)
    axes[0, 0].legend(fontsize=6, ncol=4)
    ref, rec = config['reference'], config['recommended']
    r_ref, r_rec = _nominal(results, ref), _nominal(results, rec)
    ratio = [r_rec[cid]['t_09'] / r_ref[cid]['t_09'] if cid in r_ref and cid in r_rec
             else math.nan for cid in ids]
    floor = [r_rec[cid]['floor_t09'] / r_ref[cid]['t_09'] if cid in r_ref and cid in r_rec
             else math.nan for cid in ids]
    axes[1, 0].plot(x, ratio, 'o', label=f'{rec} / {ref}')
    axes[1, 0].plot(x, floor, 'k_', ms=12, label='physical floor / ' + ref)
    axes[1, 0].axhline(T09_RATIO_LIMIT, color='k', lw=0.7, ls='--',
                       label=f'goal {T09_RATIO_LIMIT:g}')
    axes[1, 0].set_yscale('log')
    axes[1, 0].set_ylabel('time to 0.9 f_d ratio (1)')
    axes[1, 0].set_title(f'time to 0.9 f_d against {ref}', fontsize=9)
    axes[1, 0].legend(fontsize=7)
    for ax in axes[:, 0]:
        _plain_log_ticks(ax)
        ax.set_xticks(x)
        ax.set_xticklabels([case_name(cid) for cid in ids], rotation=70, fontsize=6)
    fig.tight_layout()
    return fig


def write_plots(out_dir, results, config):
    """Write the PNGs and return ``{name: file name}``."""
    out = Path(out_dir)
    names = {}
    for gap in config['gaps']:
        name = f'forces_gap_{int(round(1e6 * float(gap)))}um.png'
        plot_forces(results, config, float(gap), out / name)
        names[f'forces {1e3 * float(gap):g} mm'] = name
    if any(c.prior is not None for c, _ in results.values()):
        plot_estimates(results, config, out / 'estimates.png')
        names['estimates'] = 'estimates.png'
    plot_summary(results, config, out / 'summary.png')
    names['summary'] = 'summary.png'
    return names


# ---------------------------------------------------------------- report
METRIC_KEYS = ('peak_ratio', 'contact_losses', 'first_motion', 'first_contact', 't_09',
               'settling', 'steady_rms', 'steady_bias', 'retreat_share', 'floor_t09', 'k_end',
               'k_error', 'k_converged', 'td_end', 'td_error', 'td_converged', 'duration')


def write_report(out_dir, results, config, wall_time, plots):
    """Write ``report.md`` (goals, every table, plots) and ``metrics.csv``."""
    out = Path(out_dir)
    ref, rec = config['reference'], config['recommended']
    timed = [c for c in (ref, 'guard', rec) if c in _controllers(results)]
    lines = ['# First-contact study', '',
             'Generated by `experiments first-contact` on '
             f"the `{config['preset']}` preset: {len(results)} runs in {wall_time:.0f} s.", '',
             '## Goals', '', *goal_lines(results, config), '',
             '## First-impact peak / f_d and contact losses', '', peak_table(results), '',
             '## Approach, rise and accuracy', '',
             'Times in s after the start; `floor t_0.9` is the shortest time to 0.9 f_d any '
             'controller can have with a peak of at most 1.2 f_d (docs/first-contact.md); '
             f'steady RMS over the last {STEADY_WINDOW:g} s; retreat share: approach cycles '
             'in the retreat branch of (36c).', '',
             timing_table(results, config, timed), '',
             f'## Estimates of `{rec}`', '', estimate_table(results, config), '',
             '## Wrong priors', '', prior_table(results, config), '']
    for title, name in plots.items():
        lines += [f'![{title}]({name})', '']
    (out / 'report.md').write_text('\n'.join(lines))
    rows = ['case,controller,prior,' + ','.join(METRIC_KEYS)]
    for c, r in results.values():
        values = [r.metrics.get(k, math.nan) for k in METRIC_KEYS]
        rows.append(','.join([case_name(c.case_id), c.controller,
                              '' if c.prior is None else prior_name(c.prior)]
                             + [f'{v:.6g}' for v in values]))
    (out / 'metrics.csv').write_text('\n'.join(rows) + '\n')


def summary_block(results, config, report_dir):
    """Return the generated block of the study's page: goals and the main tables."""
    ref, rec = config['reference'], config['recommended']
    timed = [c for c in (ref, 'guard', rec) if c in _controllers(results)]
    rel = Path(report_dir)
    lines = ['Generated by `experiments first-contact` on '
             f"the `{config['preset']}` preset ({len(results)} runs); full tables in "
             f'[{rel}/report.md]({rel}/report.md).', '', '### Goals', '',
             *goal_lines(results, config), '',
             '### First-impact peak / f_d and contact losses', '', peak_table(results), '',
             '### Approach, rise and accuracy', '', timing_table(results, config, timed), '']
    return '\n'.join(lines)


def update_doc(path, results, config, report_dir):
    """Replace the generated block of a markdown file (between DOC_BEGIN and DOC_END)."""
    path = Path(path)
    text = path.read_text()
    if DOC_BEGIN not in text or DOC_END not in text:
        raise ValueError(f'{path}: no generated block ({DOC_BEGIN} ... {DOC_END})')
    head, rest = text.split(DOC_BEGIN, 1)
    _, tail = rest.split(DOC_END, 1)
    block = summary_block(results, config, report_dir)
    # The same figure marker as ``make docs`` writes (``study.figures``), so both agree.
    path.write_text(f'{head}{DOC_BEGIN}\n<!-- fig:{DOC_FIGURE} -->{block.strip()}<!-- /fig -->\n'
                    f'{DOC_END}{tail}')


# ---------------------------------------------------------------- command line
def study(out_dir, quick=False, jobs=2, config_path=CONFIG_PATH, progress=None, doc=None,
          preset=None):
    """
    Run the study, write report, plots and CSV into ``out_dir``; return the results.

    ``preset`` replaces the plant preset of the study file (``sim.plant.PRESETS``).
    """
    config = load_config(config_path, quick=quick)
    if preset is not None:
        if preset not in PRESETS:
            raise ValueError(f'unknown preset {preset!r}; choose {one_of(PRESETS)}')
        config['preset'] = preset
    cases = build_cases(config)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = run_cases(cases, config, jobs=jobs, progress=progress)
    plots = write_plots(out, results, config)
    write_report(out, results, config, time.perf_counter() - t0, plots)
    if doc is not None:
        report_dir = os.path.relpath(out, Path(doc).resolve().parent)
        update_doc(doc, results, config, report_dir)
    return results, config


def main(argv=None):
    """Run the study; return 0, or 2 with a one-line error on bad input."""
    parser = argparse.ArgumentParser(
        prog='experiments first-contact',
        description='First-impact peak, approach cost and online estimates (first-contact '
                    'guard, estimate_stiffness, estimate_deadtime) against eq. (36) and the '
                    'baselines.')
    parser.add_argument('--out', default='out/first_contact', help='output directory')
    parser.add_argument('--quick', action='store_true',
                        help="reduced set (the config's quick section), for tests")
    parser.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1),
                        help='worker processes (default: up to 2)')
    parser.add_argument('--config', default=str(CONFIG_PATH), help='study file (YAML)')
    parser.add_argument('--doc', default=None, help='markdown file whose generated block to '
                        'rewrite (docs/first-contact.md)')
    parser.add_argument('--preset', default=None, help='plant preset instead of the study '
                        f"file's ({one_of(PRESETS)})")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        print(f'first-contact: error: --jobs must be >= 1, got {args.jobs}', file=sys.stderr)
        return 2

    def progress(done, total, case, result):
        print(f'[first-contact {done}/{total}] {case.key}: {case.scenario.duration:.0f} s '
              f'simulated in {result.wall_time:.1f} s', file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    try:
        results, config = study(args.out, quick=args.quick, jobs=args.jobs,
                                config_path=args.config, progress=progress, doc=args.doc,
                                preset=args.preset)
    except (ValueError, OSError, KeyError, TypeError) as exc:
        print(f'first-contact: error: {" ".join(str(exc).split())}', file=sys.stderr)
        return 2
    print('\n'.join(goal_lines(results, config)))
    print(f'\nwrote {Path(args.out) / "report.md"} ({len(results)} runs) in '
          f'{time.perf_counter() - t0:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
