"""
The comparison's report: its tables, ``report.md``, ``metrics.csv`` and the PNG plots.

``tools.compare`` (``experiments compare``) writes them from the runs of ``study.compare``;
the verdict in the report is :func:`study.compare_verdict.verdict_lines` of the ranking that the
docs quote from ``docs/results/compare.json``.
"""

import math
from pathlib import Path
import subprocess

from hydro_force_control.algorithms import make_controller
from hydro_force_control.hydraulics import QuasiStaticModel
from hydro_force_control.plotting import pyplot
from hydro_force_control.sim.plant import PlantParams
from hydro_force_control.study.compare import GROUP_TITLES, GROUPS, make_scenario
from hydro_force_control.study.compare_verdict import (case_ids, controllers_of, ranking,
                                                       runs_of, verdict_lines)
from hydro_force_control.text import markdown_table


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
            sc = make_scenario(config, c, 'tuning', 'rubber', td, td)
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


def verdict_block(results):
    """Return the report's verdict: the run count and revision, then the verdict's lines."""
    return [f'`experiments compare` at revision `{_git_revision()}` on the `paper_lab` preset; '
            f'{len(results)} runs.', '', *verdict_lines(ranking(results), controllers_of(results))]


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
             '## Verdict', '', *verdict_block(results), '',
             'Score: a run with contact losses ranks below any run without; then the worst '
             'steady RMS error over the plateaus (steps) or the RMS of `f - f_d` (chirp).', '',
             '## Tuning applied', '', tuning_table(config), '']
    ids = case_ids(results)
    lines += [f"## {GROUP_TITLES['E3']}", '']
    for cid in [c for c in ids if c[0] == 'E3']:
        lines += [f'### {cid[1]}', '', case_table(runs_of(results, cid)), '']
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
        lines += [chirp_table(runs_of(results, cid)), '']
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


# ---------------------------------------------------------------- plots
def plot_e3(results, path):
    """Force and position of every controller in each E3 case (one column per case)."""
    plt = pyplot()
    ids = [c for c in case_ids(results) if c[0] == 'E3']
    fig, axes = plt.subplots(2, len(ids), figsize=(5.0 * len(ids) + 1, 6.0), squeeze=False,
                             sharex='col')
    for col, cid in enumerate(ids):
        runs = runs_of(results, cid)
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
