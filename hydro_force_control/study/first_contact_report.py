"""
The first-contact study's report: its tables, plots, ``report.md`` and ``metrics.csv``.

The tables and the goals are rendered from the study's named results (``first_contact_goals``,
``{key: value}`` as ``results.json`` and docs/results/first_contact.json hold them), so the
report and the generated block of docs/first-contact.md (:func:`summary_block`, a block of
``tools.docs``) come from the same numbers. The plots and ``metrics.csv`` need the runs' traces
and metrics.
"""

import math
from pathlib import Path

from hydro_force_control.plotting import pyplot
from hydro_force_control.sim.plant import PlantParams
from hydro_force_control.study.first_contact_goals import goal_lines
from hydro_force_control.study.first_contact_runs import (
    case_ids, case_name, controllers, ESTIMATE_TOLERANCE, nominal, PEAK_LIMIT,
    PLOTTED_CONTROLLERS, prior_name, T09_RATIO_LIMIT, tag, total_deadtime)
from hydro_force_control.text import markdown_table
import numpy as np


# ---------------------------------------------------------------- tables
def _fmt(value, fmt='{:.2f}', nan='-'):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return nan
    return fmt.format(value)


def peak_table(v):
    """Return peak / f_d and contact losses of every controller, one row per case."""
    ctrls = v['controllers']
    rows = []
    for i, name in enumerate(v['case_names']):
        rows.append([name] + [f"{_fmt(v[f'{tag(c)}_peak_ratio'][i])} / "
                              f"{v[f'{tag(c)}_contact_losses'][i]}" for c in ctrls])
    return markdown_table(['case'] + ctrls, rows)


def timed_controllers(v):
    """Return the controllers of the timing table: the reference, the guard, the recommended."""
    return [c for c in (v['reference'], 'guard', v['recommended']) if c in v['controllers']]


def timing_table(v, controllers):
    """Return approach and accuracy of ``controllers``, one row per case."""
    ref, rec = v['reference'], v['recommended']
    r, f = tag(rec), tag(ref)
    head = ['case', 'floor t_0.9 (s)']
    for ctrl in controllers:
        head += [f'{ctrl}: contact / t_0.9 / settle (s)', f'{ctrl}: steady RMS (N)']
    head += [f't_0.9 {rec} / {ref}', f'floor / {ref}', f'retreat share {ref} / {rec}']
    rows = []
    for i, name in enumerate(v['case_names']):
        cells = [name, _fmt(v['floor_t_09'][i])]
        for ctrl in controllers:
            t = tag(ctrl)
            cells += [f"{_fmt(v[f'{t}_first_contact'][i], nan='never')} / "
                      f"{_fmt(v[f'{t}_t_09'][i], nan='never')} / "
                      f"{_fmt(v[f'{t}_settling'][i], nan='never')}",
                      _fmt(v[f'{t}_steady_rms'][i], '{:.1f}')]
        cells += [_fmt(v[f't_09_{r}_over_{f}'][i]), _fmt(v[f'floor_t_09_over_{f}'][i]),
                  f"{_fmt(v[f'{f}_retreat_share'][i], '{:.0f}%')} / "
                  f"{_fmt(v[f'{r}_retreat_share'][i], '{:.0f}%')}"]
        rows.append(cells)
    return markdown_table(head, rows)


def prior_table(v):
    """Return the estimates with wrong priors: one row per case and prior."""
    tol = v['estimate_tolerance']
    head = ['case', 'prior', 'K^_r error (end)', f'K^_r within {tol:g} % after contact (s)',
            'T^_d error (end)', f'T^_d within {tol:g} % after motion (s)', 'peak / f_d',
            'contact losses', 'steady RMS (N)', 'steady RMS / true priors']
    rows = []
    for i, name in enumerate(v['case_names']):
        for prior, pt in zip(v['priors'], v['prior_tags']):
            p = f'prior_{pt}'
            rows.append([name, prior, f"{v[f'{p}_k_error'][i]:+.1f} %",
                         _fmt(v[f'{p}_k_converged'][i], nan='never'),
                         f"{v[f'{p}_td_error'][i]:+.1f} %",
                         _fmt(v[f'{p}_td_converged'][i], nan='never'),
                         _fmt(v[f'{p}_peak_ratio'][i]), str(v[f'{p}_contact_losses'][i]),
                         _fmt(v[f'{p}_steady_rms'][i], '{:.1f}'),
                         _fmt(v[f'{p}_steady_ratio'][i])])
    return markdown_table(head, rows)


def estimate_table(v):
    """Return the final estimates of the recommended controller (true priors) per case."""
    r = tag(v['recommended'])
    rows = [[name, f"{v[f'{r}_k_end'][i]:.3g} ({v[f'{r}_k_error'][i]:+.1f} %)",
             f"{v[f'{r}_td_end'][i]:.3f} ({v[f'{r}_td_error'][i]:+.1f} %)"]
            for i, name in enumerate(v['case_names'])]
    return markdown_table(['case', 'K^_r at the end (N/m)', 'T^_d at the end (s)'], rows)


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


def forces_figure(results, config, gap):
    """
    Return the figure of the force of the plotted controllers per (T_d, environment), one gap.

    All panels share the time and force axes, so the deadtimes and blocks compare at a glance.
    The figures of this module are not saved; the caller saves and closes them.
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


def estimates_figure(results, config):
    """Return the figure of ``K^_r / K_r`` and ``T^_d / T_tot`` from the wrong priors."""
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


def summary_figure(results, config):
    """Return the figure of every peak / f_d, and of the time ratio with its floor."""
    plt = pyplot()
    ids = case_ids(results)
    ctrls = controllers(results)
    fig, axes = plt.subplots(2, 1, figsize=(11.0, 7.0), squeeze=False)
    x = np.arange(len(ids))
    for ctrl in ctrls:
        runs = nominal(results, ctrl)
        axes[0, 0].plot(x, [runs.get(cid, {}).get('peak_ratio', math.nan) for cid in ids],
                        'o', ms=4, label=ctrl)
    axes[0, 0].axhline(PEAK_LIMIT, color='k', lw=0.7, ls='--', label=f'goal {PEAK_LIMIT:g}')
    axes[0, 0].set_yscale('log')
    axes[0, 0].set_ylabel('peak force / f_d (1)')
    axes[0, 0].set_title('first-impact peak per case', fontsize=9)
    axes[0, 0].legend(fontsize=6, ncol=4)
    ref, rec = config['reference'], config['recommended']
    r_ref, r_rec = nominal(results, ref), nominal(results, rec)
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
        _save(forces_figure(results, config, float(gap)), out / name)
        names[f'forces {1e3 * float(gap):g} mm'] = name
    if any(c.prior is not None for c, _ in results.values()):
        _save(estimates_figure(results, config), out / 'estimates.png')
        names['estimates'] = 'estimates.png'
    _save(summary_figure(results, config), out / 'summary.png')
    names['summary'] = 'summary.png'
    return names


# ---------------------------------------------------------------- report
METRIC_KEYS = ('peak_ratio', 'contact_losses', 'first_motion', 'first_contact', 't_09',
               'settling', 'steady_rms', 'steady_bias', 'retreat_share', 'floor_t09', 'k_end',
               'k_error', 'k_converged', 'td_end', 'td_error', 'td_converged', 'duration')


def write_report(out_dir, v, wall_time, plots):
    """Write ``report.md`` (goals, every table, plots) from summary values ``v``."""
    out = Path(out_dir)
    rec = v['recommended']
    lines = ['# First-contact study', '',
             'Generated by `experiments first-contact` on '
             f"the `{v['preset']}` preset: {v['runs']} runs in {wall_time:.0f} s.", '',
             '## Goals', '', *goal_lines(v), '',
             '## First-impact peak / f_d and contact losses', '', peak_table(v), '',
             '## Approach, rise and accuracy', '',
             'Times in s after the start; `floor t_0.9` is the shortest time to 0.9 f_d any '
             f"controller can have with a peak of at most {v['peak_limit']:g} f_d "
             '(docs/first-contact.md); steady RMS over the last '
             f"{v['steady_window']:g} s; retreat share: approach cycles in the retreat branch "
             'of (36c).', '',
             timing_table(v, timed_controllers(v)), '',
             f'## Estimates of `{rec}`', '', estimate_table(v), '',
             '## Wrong priors', '', prior_table(v), '']
    for title, name in plots.items():
        lines += [f'![{title}]({name})', '']
    (out / 'report.md').write_text('\n'.join(lines))


def write_metrics(out_dir, results):
    """Write ``metrics.csv``: one row per run, every metric of :data:`METRIC_KEYS`."""
    rows = ['case,controller,prior,' + ','.join(METRIC_KEYS)]
    for c, r in results.values():
        values = [r.metrics.get(k, math.nan) for k in METRIC_KEYS]
        rows.append(','.join([case_name(c.case_id), c.controller,
                              '' if c.prior is None else prior_name(c.prior)]
                             + [f'{x:.6g}' for x in values]))
    (Path(out_dir) / 'metrics.csv').write_text('\n'.join(rows) + '\n')


#: Where the committed report lives, relative to docs/first-contact.md.
REPORT_DIR = 'first_contact'


def summary_block(v):
    """Return the generated block of docs/first-contact.md: goals and the main tables."""
    lines = ['Generated by `experiments first-contact` on '
             f"the `{v['preset']}` preset ({v['runs']} runs); full tables in "
             f'[{REPORT_DIR}/report.md]({REPORT_DIR}/report.md).', '', '### Goals', '',
             *goal_lines(v), '',
             '### First-impact peak / f_d and contact losses', '', peak_table(v), '',
             '### Approach, rise and accuracy', '', timing_table(v, timed_controllers(v)), '']
    return '\n'.join(lines)
