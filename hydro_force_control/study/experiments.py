"""
The paper's experiments E0-E5 as offline simulations, with a metrics table, report and plots.

``experiments [E0 .. E5 | all] --out DIR`` (``hydro_force_control.tools.experiments``) runs
the experiment files in ``config/scenarios`` (each a base ``scenario`` plus ``runs`` that
override it), prints a metrics table, and writes ``DIR/report.md`` and ``DIR/<id>.png`` in the
style of the paper's figures: force and target, position, proxy velocity before/after the
stabilizer, and the energy ``V*_RE`` against ``V_D``.
"""

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
import math
from pathlib import Path
import time
from typing import Tuple

from hydro_force_control.plotting import pyplot
from hydro_force_control.resources import scenario_dir
from hydro_force_control.sim.plant import PlantParams
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.sim.simulation import simulate
from hydro_force_control.study.metrics import evaluate
from hydro_force_control.text import markdown_table
from hydro_force_control.yamlio import load_yaml

EXPERIMENT_IDS = ('E0', 'E1', 'E2', 'E3', 'E4', 'E5')


@dataclass(frozen=True)
class Experiment:
    """An experiment file: id, title, what the paper reports, and labelled scenarios."""

    id: str  # noqa: A003 (the experiment's id, E0 .. E5)
    title: str
    paper: str
    runs: Tuple[Tuple[str, Scenario], ...]


@dataclass
class RunResult:
    """One simulated run: its label, scenario, trace, metrics and wall time (s)."""

    label: str
    scenario: Scenario
    trace: object
    metrics: dict
    wall_time: float


def load_experiment(path):
    """Read an experiment file: ``scenario`` (the base) and ``runs`` (overrides with labels)."""
    spec = load_yaml(path)
    base = Scenario.from_dict(spec.get('scenario', {}))
    runs = spec.get('runs') or [{'label': spec.get('experiment', Path(path).stem)}]
    if not isinstance(runs, list):
        raise ValueError(f'{path}: runs must be a list')
    scenarios = []
    for i, run in enumerate(runs):
        if not isinstance(run, dict) or 'label' not in run:
            raise ValueError(f'{path}: run {i} needs a label')
        run = dict(run)
        label = str(run.pop('label'))
        exp_id = str(spec.get('experiment', Path(path).stem))
        run.setdefault('name', f'{exp_id} {label}')
        try:
            scenarios.append((label, Scenario.from_dict(run, base=base)))
        except ValueError as exc:
            raise ValueError(f'{path}: run {label!r}: {exc}') from None
    return Experiment(id=str(spec.get('experiment', Path(path).stem)),
                      title=str(spec.get('title', '')), paper=str(spec.get('paper', '')),
                      runs=tuple(scenarios))


def with_plant_preset(experiment, preset):
    """Return ``experiment`` with every run's plant replaced by ``preset`` (same environment)."""
    runs = tuple((label, replace(s, plant=PlantParams.preset(preset,
                                                             environment=s.plant.environment)))
                 for label, s in experiment.runs)
    return replace(experiment, title=f'{experiment.title} [{preset} plant]', runs=runs)


def experiment_path(exp_id):
    """Return the path of experiment ``exp_id`` (e.g. 'E3') in the package's scenarios."""
    return scenario_dir() / f'{exp_id}.yaml'


def _run_one(job):
    label, scenario = job
    t0 = time.perf_counter()
    trace = simulate(scenario)
    wall = time.perf_counter() - t0
    return RunResult(label, scenario, trace, evaluate(trace, scenario), wall)


def run_experiment(experiment, jobs=1, progress=None):
    """
    Simulate every run of ``experiment`` and return the :class:`RunResult` list (in order).

    ``jobs`` > 1 runs them in worker processes (each run is deterministic, so the results do not
    depend on it). ``progress(done, total, result)`` is called as runs finish.
    """
    work = list(experiment.runs)
    results = [None] * len(work)
    if jobs > 1 and len(work) > 1:
        with ProcessPoolExecutor(max_workers=min(jobs, len(work))) as pool:
            futures = [pool.submit(_run_one, job) for job in work]
            for i, future in enumerate(futures):
                results[i] = future.result()
                if progress:
                    progress(i + 1, len(work), results[i])
    else:
        for i, job in enumerate(work):
            results[i] = _run_one(job)
            if progress:
                progress(i + 1, len(work), results[i])
    return results


# ---------------------------------------------------------------- table and report
COLUMNS = (
    ('settling_time_max', 'settle max (s)', '{:.2f}'),
    ('overshoot_max_pct', 'overshoot max (%)', '{:.0f}'),
    ('steady_rms_max', 'steady RMS max (N)', '{:.1f}'),
    ('steady_bias_max_abs', 'abs bias max (N)', '{:.1f}'),
    ('oscillation_max', 'oscillation (N)', '{:.1f}'),
    ('frequency', 'freq (Hz)', '{:.2f}'),
    ('contact_losses', 'contact losses', '{:d}'),
    ('relief_fraction', 'at relief (%)', '{:.1%}'),
    ('stabilizer_active_fraction', 'stabilizer active', '{:.0%}'),
    ('max_abs_velocity', 'max abs v (mm/s)', '{:.1f}'),
)


def _fmt(key, fmt, value):
    if value is None:
        return '-'
    if isinstance(value, float) and math.isnan(value):
        return 'never' if key == 'settling_time_max' else '-'
    if key == 'max_abs_velocity':
        value *= 1e3
    if key == 'relief_fraction':
        return '{:.1f}'.format(100.0 * value)
    return fmt.format(value)


def metrics_table(experiment, results):
    """Return a markdown table of the summary metrics of an experiment's runs."""
    if experiment.id == 'E0' or all(r.scenario.command is not None for r in results):
        return markdown_table(
            ('run', 'motion onset delay (ms)', 'max abs v (mm/s)'),
            [(r.label, ', '.join(f'{1e3 * d:.0f}' for d in r.metrics['onset_delays']),
              f"{1e3 * r.metrics['max_abs_velocity']:.0f}") for r in results])
    chirp = any('chirp_gain_min' in r.metrics for r in results)
    head = ['run'] + [title for _, title, _ in COLUMNS]
    if chirp:
        head += ['gain 0.125 Hz', 'gain 0.25 Hz', 'gain 0.4 Hz', 'phase 0.4 Hz (deg)']
    rows = []
    for r in results:
        cells = [r.label] + [_fmt(k, fmt, r.metrics.get(k)) for k, _, fmt in COLUMNS]
        if chirp:
            cycles = r.metrics['chirp']
            for freq in (0.125, 0.25, 0.4):
                c = min(cycles, key=lambda c: abs(c['frequency'] - freq))
                cells.append(f"{c['gain']:.2f}")
            cells.append(f"{cycles[-1]['phase_deg']:.0f}")
        rows.append(cells)
    return markdown_table(head, rows)


def write_report(out_dir, experiments_results, wall_time, preset='paper_lab', scorecard=False):
    """
    Write ``report.md`` with every experiment's table, the paper's claim and its plot.

    ``scorecard`` adds a link to ``scorecard.md`` (written beside it by the caller).
    """
    out_dir = Path(out_dir)
    lines = ['# Simulated experiments E0-E5', '',
             'Offline closed-loop runs of `config/scenarios/E*.yaml` against the '
             f'`{preset}`',
             'plant preset (one preset for all experiments). Metrics per '
             '`hydro_force_control/study/metrics.py`:',
             'settling into max(5 % of the step, 10 N) and staying there over the last 2 s of',
             'each plateau; steady values over those last 2 s; "oscillation" is half the',
             'peak-to-peak force there.', '']
    if scorecard:
        lines += ['Every claim of the paper about these experiments, with what was measured: '
                  '[scorecard.md](scorecard.md).', '']
    lines += [f'Total wall time: {wall_time:.1f} s.', '']
    for experiment, results in experiments_results:
        simulated = sum(r.scenario.duration for r in results)
        lines += [f'## {experiment.id}: {experiment.title}', '',
                  f'Paper: {experiment.paper}.', '',
                  metrics_table(experiment, results), '',
                  f'{len(results)} runs, {simulated:.0f} simulated s in '
                  f'{sum(r.wall_time for r in results):.1f} s of CPU.', '',
                  f'![{experiment.id}]({experiment.id}.png)', '']
    (out_dir / 'report.md').write_text('\n'.join(lines))


# ---------------------------------------------------------------- plots
def plot_experiment(experiment, results, path):
    """Draw the experiment in the style of the paper's figures and save it as a PNG."""
    plt = pyplot()

    if all(r.scenario.command is not None for r in results):
        fig, axes = plt.subplots(2, len(results), figsize=(4.5 * len(results), 5.0),
                                 squeeze=False, sharex=True)
        for col, r in enumerate(results):
            tr = r.trace
            axes[0, col].plot(tr.t, tr.u_cmd, 'k', lw=1)
            axes[0, col].set_title(r.label)
            axes[0, col].set_ylabel('u')
            axes[1, col].plot(tr.t, 1e3 * tr.velocity, 'b', lw=1)
            axes[1, col].set_ylabel('v (mm/s)')
            axes[1, col].set_xlabel('t (s)')
            for d in r.metrics['onset_delays']:
                axes[1, col].axvline(0.2 + d, color='tab:red', lw=0.6)
            axes[1, col].set_xlim(0.1, 0.5)
        fig.suptitle(f'{experiment.id}: {experiment.title}')
        fig.tight_layout()
        fig.savefig(path, dpi=90)
        plt.close(fig)
        return
    overlay = len(results) > 6
    chirp = results[0].scenario.target.kind == 'chirp'
    if overlay:
        groups = {}
        for r in results:
            groups.setdefault(r.scenario.deadtime, []).append(r)
        columns = list(groups.values())
    else:
        columns = [[r] for r in results]
    rows = 5 if chirp else 4
    fig, axes = plt.subplots(rows, len(columns), figsize=(4.2 * len(columns) + 1, 2.1 * rows + 1),
                             squeeze=False, sharex='col' if not chirp else False)
    for col, group in enumerate(columns):
        ax_f, ax_p, ax_v, ax_e = axes[0, col], axes[1, col], axes[2, col], axes[3, col]
        for r in group:
            tr = r.trace
            lw = 0.8
            label = r.label if overlay else None
            ax_f.plot(tr.t, tr.f, lw=lw, label=label or 'f')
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
        title = (f'T_d = {group[0].scenario.deadtime:g} s' if overlay else group[0].label)
        ax_f.set_title(title, fontsize=9)
        ax_f.set_ylabel('force (N)')
        ax_p.set_ylabel('position (mm)')
        ax_v.set_ylabel('velocity (mm/s)')
        ax_e.set_ylabel('energy (J)')
        vmax = 1e3 * max(abs(group[0].scenario.controller.velocity_bound_min),
                         group[0].scenario.controller.velocity_bound_max)
        ax_v.set_ylim(-2.5 * vmax, 2.5 * vmax)
        ax_e.set_ylim(-0.2, 1.2)
        ax_f.legend(fontsize=6, loc='upper left', ncol=2 if overlay else 1)
        if not overlay:
            ax_v.legend(fontsize=6, loc='upper right')
            ax_e.legend(fontsize=6, loc='upper right')
        if chirp:
            ax_g = axes[4, col]
            cycles = group[0].metrics['chirp']
            ax_g.plot([c['frequency'] for c in cycles], [c['gain'] for c in cycles], 'o-',
                      ms=2, label='gain')
            ax_g.set_xlabel('frequency (Hz)')
            ax_g.set_ylabel('gain |F|/|F_d|')
            ax_g.set_ylim(0.0, 1.5)
            ax_g.axhline(1.0, color='0.6', lw=0.6)
            ax_ph = ax_g.twinx()
            ax_ph.plot([c['frequency'] for c in cycles], [c['phase_deg'] for c in cycles],
                       's-', ms=2, color='tab:orange', label='phase')
            ax_ph.set_ylabel('phase (deg)', color='tab:orange')
            ax_ph.set_ylim(-180.0, 30.0)
        axes[3, col].set_xlabel('t (s)')
    fig.suptitle(f'{experiment.id}: {experiment.title}', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
