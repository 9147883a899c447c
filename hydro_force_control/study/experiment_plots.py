"""
The figures of the experiments E0-E5 in the style of the paper's (``experiments`` writes them).

:func:`plot_experiment` saves one PNG per experiment: open-loop runs (E0) show the command and
the plant velocity with the motion onset; step targets (E1-E4) force, position, proxy velocity
before/after the stabilizer and the energy ``V*_RE`` against ``V_D``; the 300 s chirp of E5 the
force envelope per cycle, zoomed windows at :data:`~hydro_force_control.study.experiments.
CHIRP_FREQUENCIES`, and gain and phase per cycle.
"""

import math

from hydro_force_control.plotting import pyplot
from hydro_force_control.study.experiments import CHIRP_FREQUENCIES
import numpy as np


def plot_experiment(experiment, results, path):
    """Draw the experiment (:func:`experiment_figure`) and save it as a PNG at ``path``."""
    plt = pyplot()
    fig = experiment_figure(experiment, results)
    try:
        fig.savefig(path, dpi=90)
    finally:
        plt.close(fig)


def experiment_figure(experiment, results):
    """
    Return the experiment's matplotlib Figure in the style of the paper's figures (not saved).

    Open-loop runs (E0) show the command and the plant velocity with the motion onset; step
    targets (E1-E4) force, position, proxy velocity and energy per run (or per deadtime when
    there are many runs); the chirp (E5) the per-cycle force envelope, zoomed windows at
    :data:`CHIRP_FREQUENCIES`, and the gain and phase per cycle. Within a figure the force axes
    share one scale, and so do the time axes of runs that span the same time. The caller
    closes the figure (``pyplot().close(fig)``).
    """
    plt = pyplot()
    if all(r.scenario.command is not None for r in results):
        fig = _onset_figure(plt, results)
    elif results[0].scenario.target.kind == 'chirp':
        fig = _chirp_figure(plt, results)
    else:
        fig = _steps_figure(plt, results)
    fig.suptitle(f'{experiment.id}: {experiment.title}', fontsize=10)
    return fig


def _command_steps(trace):
    # The samples where the open-loop command steps to a non-zero level: the steps that
    # metrics.onset_delays measures the delays from, found the same way.
    u = trace.u_cmd
    return np.nonzero((u[1:] != u[:-1]) & (u[1:] != 0.0))[0] + 1


def _onset_figure(plt, results):
    fig, axes = plt.subplots(2, len(results), figsize=(4.5 * len(results), 5.0),
                             squeeze=False, sharex=True, layout='constrained')
    for col, r in enumerate(results):
        tr = r.trace
        ax_u, ax_v = axes[0, col], axes[1, col]
        ax_u.plot(tr.t, tr.u_cmd, 'k', lw=1, label='u')
        ax_u.set_title(r.label, fontsize=9)
        ax_u.set_ylabel('valve command u (1)')
        ax_v.plot(tr.t, 1e3 * tr.velocity, 'b', lw=1, label='v (plant)')
        ax_v.set_ylabel('velocity (mm/s)')
        ax_v.set_xlabel('t (s)')
        steps = _command_steps(tr)
        for k, d in zip(steps, r.metrics['onset_delays']):
            t_step = float(tr.t[k])
            for ax in (ax_u, ax_v):
                ax.axvline(t_step, color='0.5', ls=':', lw=0.8,
                           label=f'command step {t_step:.2f} s' if ax is ax_v else None)
            if math.isnan(d):
                ax_v.plot([], [], ' ', label='no motion onset')
            else:
                ax_v.axvline(t_step + d, color='tab:red', lw=0.8,
                             label=f'motion onset {t_step + d:.3f} s (+{1e3 * d:.0f} ms)')
        ax_v.legend(fontsize=7, loc='center right')
        if len(steps):
            ax_v.set_xlim(float(tr.t[steps[0]]) - 0.1, float(tr.t[steps[-1]]) + 0.3)
    return fig


def _shared_time_span(results):
    return len({(round(float(r.trace.t[0]), 6), round(float(r.trace.t[-1]), 6))
                for r in results}) == 1


def _share_rows(axes, rows):
    # One scale per row across the columns: the first column's axis carries the tick labels.
    for row in rows:
        for ax in axes[row, 1:]:
            ax.sharey(axes[row, 0])
            ax.tick_params(labelleft=False)


def _velocity_bounds(ax, scenario):
    # Dotted lines at the stabilizer's bounds v_N and v_P (eq. 36c) when it is on; the axis
    # spans 2.5 times the larger bound either way, so the columns compare.
    c = scenario.controller
    if c.stabilizer_enabled:
        for value in (c.velocity_bound_min, c.velocity_bound_max):
            ax.axhline(1e3 * value, color='0.4', ls=':', lw=0.7)
    vmax = 1e3 * max(abs(c.velocity_bound_min), c.velocity_bound_max)
    ax.set_ylim(-2.5 * vmax, 2.5 * vmax)


def _label_prefix(labels):
    # The words all labels of a group start with (e.g. 'Td=0.3 '), left out of its legend.
    prefix = labels[0]
    for label in labels[1:]:
        while not label.startswith(prefix):
            prefix = prefix[:-1]
    return prefix[:prefix.rfind(' ') + 1] if len(labels) > 1 else ''


def _steps_figure(plt, results):
    overlay = len(results) > 6
    if overlay:
        groups = {}
        for r in results:
            groups.setdefault(r.scenario.deadtime, []).append(r)
        columns = list(groups.values())
    else:
        columns = [[r] for r in results]
    fig, axes = plt.subplots(4, len(columns), figsize=(4.0 * len(columns) + 1.0, 9.4),
                             squeeze=False, sharex=True if _shared_time_span(results) else 'col',
                             layout='constrained')
    # Force, proxy velocity and energy mean the same in every column: one scale per row, so
    # the columns compare at a glance. Position keeps its own axis per column: where the rod
    # stands depends on each environment's contact point and stiffness.
    _share_rows(axes, (0, 2, 3))
    lw = 0.8
    for col, group in enumerate(columns):
        ax_f, ax_p, ax_v, ax_e = axes[:, col]
        prefix = _label_prefix([r.label for r in group]) if overlay else ''
        for r in group:
            tr = r.trace
            ax_f.plot(tr.t, tr.f, lw=lw, label=r.label[len(prefix):] if overlay else 'f')
            ax_p.plot(tr.t, 1e3 * tr.position, lw=lw)
            if overlay:
                ax_v.plot(tr.t, 1e3 * tr.v_x, lw=lw)
                ax_e.plot(tr.t, tr.V_RE, lw=lw)
            else:
                ax_v.plot(tr.t, 1e3 * tr.v_x_raw, color='tab:green', lw=lw, label='v_x (13a)')
                ax_v.plot(tr.t, 1e3 * tr.v_x, color='tab:blue', lw=lw, label='v_x projected')
                ax_v.plot(tr.t, 1e3 * tr.velocity, color='0.5', lw=0.6, label='v (plant)')
                ax_e.plot(tr.t, tr.V_RE, color='tab:blue', lw=lw, label='V*_RE')
                ax_e.plot(tr.t, tr.V_D, color='tab:red', lw=lw, label='V_D')
        ax_f.plot(group[0].trace.t, group[0].trace.f_d, 'k--', lw=0.8, label='f_d')
        _velocity_bounds(ax_v, group[0].scenario)
        bounds = (' (dotted: v_N, v_P)' if group[0].scenario.controller.stabilizer_enabled
                  else '')
        ax_e.set_ylim(-0.2, 1.2)
        ax_e.set_xlabel('t (s)')
        ax_p.set_ylabel('position (mm)')
        if overlay:
            # Many runs: the legend goes above the axes (inside it would hide the curves),
            # titled with what the column's runs have in common.
            title = f'T_d = {group[0].scenario.deadtime:g} s'
            ax_f.legend(fontsize=6, ncol=4, loc='lower left', bbox_to_anchor=(0.0, 1.02, 1.0, 0.2),
                        mode='expand', borderaxespad=0.0, title=title, title_fontsize=8)
            ax_v.set_title('proxy velocity v_x' + bounds, fontsize=7)
            ax_e.set_title('energy V*_RE', fontsize=7)
        else:
            ax_f.set_title(group[0].label, fontsize=9)
            ax_f.legend(fontsize=6, loc='upper left')
            ax_v.legend(fontsize=6, loc='upper right', title=bounds.strip(' ()') or None,
                        title_fontsize=6)
            ax_e.legend(fontsize=6, loc='upper right')
    axes[0, 0].set_ylabel('force (N)')
    axes[2, 0].set_ylabel('velocity (mm/s)')
    axes[3, 0].set_ylabel('energy (J)')
    return fig


def _cycles(trace, target):
    # (start, period, mask of the samples) per chirp cycle the trace covers.
    out = []
    for start, period in zip(target.cycle_starts, target.cycle_periods):
        mask = (trace.t >= start - 1e-9) & (trace.t < start + period - 1e-9)
        if mask.any():
            out.append((start, period, mask))
    return out


def chirp_zoom_windows(target):
    """
    Return the E5 plot's zoom windows: ``(frequency (Hz), t0 (s), t1 (s))`` per entry.

    One window per :data:`CHIRP_FREQUENCIES` entry: the chirp cycle nearest that frequency
    and the one after it (before it, for the last cycle), two whole periods, so individual
    cycles of ``f_d`` and ``f`` are visible.
    """
    starts, periods = target.cycle_starts, target.cycle_periods
    chosen = []
    for want in CHIRP_FREQUENCIES:
        i = min(range(len(periods)), key=lambda i: abs(1.0 / periods[i] - want))
        if i not in chosen:
            chosen.append(i)
    windows = []
    for i in chosen:
        j = min(i, len(periods) - 2) if len(periods) > 1 else i
        t1 = starts[j + 1] + periods[j + 1] if j + 1 < len(periods) else starts[j] + periods[j]
        windows.append((1.0 / periods[i], starts[j], t1))
    return windows


def _chirp_figure(plt, results):
    target = results[0].scenario.target
    windows = chirp_zoom_windows(target)
    n_rows = 1 + len(windows) + 3
    size = (6.0 * len(results) + 1.0, 1.9 * n_rows + 1.0)
    fig, axes = plt.subplots(n_rows, len(results), figsize=size, squeeze=False,
                             layout='constrained')
    force_rows = range(1 + len(windows))
    high = len(windows)                          # the highest-frequency window's row
    v_row, e_row, g_row = high + 1, high + 2, high + 3
    _share_rows(axes, (v_row, e_row, g_row))
    # One force scale for the envelope and every zoom window of every run.
    for row in force_rows:
        for col in range(len(results)):
            if (row, col) != (0, 0):
                axes[row, col].sharey(axes[0, 0])
            if col:
                axes[row, col].tick_params(labelleft=False)
    lw = 0.9
    force_range = []
    for col, r in enumerate(results):
        tr = r.trace
        cycles = _cycles(tr, target)
        fits = r.metrics.get('chirp', [])
        # Row 0: the envelope, min and max of f and f_d over each chirp cycle (at its middle).
        ax = axes[0, col]
        mid = [s + p / 2.0 for s, p, _ in cycles]
        ax.fill_between(mid, [tr.f[m].min() for _, _, m in cycles],
                        [tr.f[m].max() for _, _, m in cycles], color='tab:blue', alpha=0.35,
                        lw=0, label='f: min to max per cycle')
        for key, label in ((np.min, 'f_d: min and max per cycle'), (np.max, None)):
            ax.plot(mid, [key(tr.f_d[m]) for _, _, m in cycles], 'k--', lw=0.8, label=label)
        for freq, t0, t1 in windows:
            ax.axvspan(t0, t1, color='tab:orange', alpha=0.25, lw=0)
            ax.text((t0 + t1) / 2.0, 0.03, f'{freq:.3g} Hz', transform=ax.get_xaxis_transform(),
                    ha='center', va='bottom', fontsize=7, color='tab:orange')
        ax.set_xlim(float(tr.t[0]), float(tr.t[-1]))
        force_range.append([min(x[m].min() for _, _, m in cycles) for x in (tr.f_d, tr.f)]
                           + [max(x[m].max() for _, _, m in cycles) for x in (tr.f_d, tr.f)])
        ax.set_xlabel('t (s) (orange: the zoomed windows below)', fontsize=8)
        ax.set_title(f'{r.label}: force envelope', fontsize=9)
        ax.legend(fontsize=6, loc='upper center', ncol=2)
        # Rows 1..: two chirp periods at each zoom frequency, with that cycle's fitted gain.
        for row, (freq, t0, t1) in enumerate(windows, start=1):
            ax = axes[row, col]
            sel = (tr.t >= t0) & (tr.t <= t1)
            ax.plot(tr.t[sel], tr.f_d[sel], 'k--', lw=0.8, label='f_d')
            ax.plot(tr.t[sel], tr.f[sel], color='tab:blue', lw=lw, label='f')
            fit = min(fits, key=lambda c: abs(c['frequency'] - freq)) if fits else None
            gain = (f": gain {fit['gain']:.2f}, phase {fit['phase_deg']:.0f} deg"
                    if fit else '')
            ax.set_title(f'{freq:.3g} Hz (period {1.0 / freq:.1f} s){gain}', fontsize=8)
            ax.set_xlim(t0, t1)
            ax.legend(fontsize=6, loc='upper right', ncol=2)
        freq, t0, t1 = windows[-1]
        sel = (tr.t >= t0) & (tr.t <= t1)
        ax_v, ax_e = axes[v_row, col], axes[e_row, col]
        ax_v.plot(tr.t[sel], 1e3 * tr.v_x_raw[sel], color='tab:green', lw=lw, label='v_x (13a)')
        ax_v.plot(tr.t[sel], 1e3 * tr.v_x[sel], color='tab:blue', lw=lw, label='v_x projected')
        ax_v.plot(tr.t[sel], 1e3 * tr.velocity[sel], color='0.5', lw=0.6, label='v (plant)')
        _velocity_bounds(ax_v, r.scenario)
        bounds = ' (dotted: v_N, v_P)' if r.scenario.controller.stabilizer_enabled else ''
        ax_v.set_title(f'proxy velocity at {freq:.3g} Hz{bounds}', fontsize=8)
        ax_v.legend(fontsize=6, loc='upper right', ncol=3)
        ax_e.plot(tr.t[sel], tr.V_RE[sel], color='tab:blue', lw=lw, label='V*_RE')
        ax_e.plot(tr.t[sel], tr.V_D[sel], color='tab:red', lw=lw, label='V_D')
        ax_e.set_ylim(-0.2, 1.2)
        ax_e.set_title(f'energy at {freq:.3g} Hz', fontsize=8)
        ax_e.legend(fontsize=6, loc='upper right', ncol=2)
        for ax in (ax_v, ax_e):
            ax.set_xlim(t0, t1)
        for ax in axes[1:e_row + 1, col]:
            ax.set_xlabel('t (s)', fontsize=8)
        # Last row: gain and phase of each cycle's least-squares fit against its frequency.
        ax_g = axes[g_row, col]
        ax_g.plot([c['frequency'] for c in fits], [c['gain'] for c in fits], 'o-', ms=2,
                  color='tab:blue', label='gain |F|/|F_d|')
        ax_g.axhline(1.0, color='0.6', lw=0.6)
        ax_g.set_ylim(0.0, 1.5)
        ax_g.set_xlabel('frequency (Hz)')
        ax_ph = ax_g.twinx()
        ax_ph.plot([c['frequency'] for c in fits], [c['phase_deg'] for c in fits], 's-', ms=2,
                   color='tab:orange', label='phase')
        ax_ph.set_ylim(-180.0, 30.0)
        if col == len(results) - 1:
            ax_ph.set_ylabel('phase (deg)', color='tab:orange')
        else:
            ax_ph.tick_params(labelright=False)
        handles = ax_g.get_legend_handles_labels()[0] + ax_ph.get_legend_handles_labels()[0]
        ax_g.legend(handles=handles, fontsize=6, loc='lower left')
        ax_g.set_title('per-cycle fit of f against f_d', fontsize=8)
    # The force scale: the target's swing with a fifth of it free above (the legends) and
    # below (the frequency labels), widened if f leaves that during the chirp.
    lo_d, lo_f, hi_d, hi_f = (min(c) if i < 2 else max(c)
                              for i, c in enumerate(zip(*force_range)))
    margin = 0.2 * (hi_d - lo_d)
    axes[0, 0].set_ylim(min(lo_d - margin, lo_f), max(hi_d + margin, hi_f))
    for row in force_rows:
        axes[row, 0].set_ylabel('force (N)')
    axes[v_row, 0].set_ylabel('velocity (mm/s)')
    axes[e_row, 0].set_ylabel('energy (J)')
    axes[g_row, 0].set_ylabel('gain |F|/|F_d| (1)', color='tab:blue')
    return fig
