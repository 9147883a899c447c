"""
The paper's experiments E0-E5 as offline simulations: runs, metrics table, report, results.

``experiments [E0 .. E5 | all] --out DIR`` (``hydro_force_control.tools.experiments``) runs
the experiment files in ``config/scenarios`` (each a base ``scenario`` plus ``runs`` that
override it), prints a metrics table, and writes ``DIR/report.md`` and one plot per experiment
(``study.experiment_plots``); ``all`` also writes the scorecard (``study.scorecard``) and the
named results as ``DIR/results.json``.

The study ``experiments`` (``experiments_ideal``: the same on the ``ideal`` preset) of
``study.results`` is :func:`doc_run` (E0-E5 and the scorecard) and :func:`summary` (the numbers
the docs quote, with units); :data:`DOC_BLOCKS` renders the scorecard's table from them.
"""

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
import math
from pathlib import Path
import time
from typing import Tuple

from hydro_force_control.resources import scenario_dir
from hydro_force_control.sim.plant import PlantParams
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.sim.simulation import simulate
from hydro_force_control.study import scorecard
from hydro_force_control.study.metrics import evaluate
from hydro_force_control.study.results import Value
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
# The chirp frequencies (Hz) the table reports the gain at and the E5 plot zooms in on: the
# first cycle, the paper's 0.25 Hz where (b)'s amplitude starts to shrink, and the last cycle.
CHIRP_FREQUENCIES = (0.125, 0.25, 0.4)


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
        head += [f'gain {freq:g} Hz' for freq in CHIRP_FREQUENCIES]
        head += [f'phase {CHIRP_FREQUENCIES[-1]:g} Hz (deg)']
    rows = []
    for r in results:
        cells = [r.label] + [_fmt(k, fmt, r.metrics.get(k)) for k, _, fmt in COLUMNS]
        if chirp:
            cycles = r.metrics['chirp']
            for freq in CHIRP_FREQUENCIES:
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


# ---------------------------------------------------------------- the study
@dataclass
class ExperimentsResult:
    """
    The experiments run on one plant preset, and the scorecard's readings of them.

    ``done``: ``[(Experiment, [RunResult, ...]), ...]`` in the order run; ``claims``: the
    :class:`~hydro_force_control.study.scorecard.ClaimResult` list, empty unless every
    experiment of :data:`EXPERIMENT_IDS` ran (the claims compare experiments with each other);
    ``wall_time``: seconds the runs took.
    """

    preset: str
    done: list
    claims: list
    wall_time: float = 0.0

    @property
    def ran(self):
        """Return ``{experiment id: [RunResult, ...]}``."""
        return {e.id: results for e, results in self.done}

    @property
    def complete(self):
        """Return True when every experiment E0-E5 ran (the scorecard is there)."""
        return set(self.ran) == set(EXPERIMENT_IDS)


def load_experiments(ids=EXPERIMENT_IDS, preset=None):
    """Return the experiments ``ids``, on plant preset ``preset`` (None: their files')."""
    experiments = [load_experiment(experiment_path(i)) for i in ids]
    if preset is not None:
        experiments = [with_plant_preset(e, preset) for e in experiments]
    return experiments


def collect(done, preset=None, wall_time=0.0):
    """Return the :class:`ExperimentsResult` of ``done``, scored when every experiment ran."""
    result = ExperimentsResult(preset or 'paper_lab', list(done), [], wall_time)
    if result.complete:
        result.claims = scorecard.score(result.ran)
    return result


def doc_run(jobs=2, preset=None):
    """Run E0-E5 (``experiments all [--preset PRESET]``, no files written) and score them."""
    t0 = time.perf_counter()
    done = [(e, run_experiment(e, jobs=jobs)) for e in load_experiments(preset=preset)]
    return collect(done, preset, time.perf_counter() - t0)


#: The study of ``study.results`` each preset's ``experiments all`` stands for.
STUDY_OF_PRESET = {'paper_lab': 'experiments', 'ideal': 'experiments_ideal'}
#: E5's chirp frequencies (Hz) the summary reads the gain and phase at: the table's and 0.2 Hz,
#: the upper end of the band of claim E5(b).
SUMMARY_CHIRP_FREQUENCIES = (0.125, 0.2, 0.25, 0.4)
E2_LABELS = {f'td_{tag}_bx_{bx}': f'Td={td} Bx={bx}'
             for td, tag in (('0.3', '0p3'), ('0.6', '0p6')) for bx in ('1e4', '5e4', '1e5')}
E3_LABELS = {'td_0p3_no_stabilizer': 'Td=0.3 no stabilizer', 'td_0p3': 'Td=0.3',
             'td_0p6': 'Td=0.6', 'td_1p2': 'Td=1.2', 'td_0p6_steel': 'Td=0.6 steel'}
E5_LABELS = {'e5a': scorecard.E5A, 'e5b': scorecard.E5B}


def _tag(x):
    """Return a number as a key fragment: 0.3 -> '0p3', 0.125 -> '0p125'."""
    return f'{x:g}'.replace('.', 'p')


def _nearest_cycle(cycles, freq):
    return min(cycles, key=lambda c: abs(c['frequency'] - freq))


def summary(result):
    """
    Return the named results of an :class:`ExperimentsResult` of every experiment.

    The scorecard (``claims_held`` of ``claims_total``, the failing ids, and ``claims``: one row
    per claim with its reading, what was measured, whether it holds and its margin) and, per
    experiment, the numbers the docs quote, keyed ``<experiment>_<run>_<quantity>``: runs
    ``u_minus``/``u_plus`` (E0), ``rubber``/``steel`` (E1), ``td_0p3_bx_1e4`` (E2),
    ``td_0p6_steel`` (E3), ``td_0p3_est_0p1`` (E4), ``e5a``/``e5b`` (E5). A quantity that does
    not exist (a plateau that never settles) is None. Raises ``ValueError`` unless every
    experiment ran.
    """
    if not result.complete:
        raise ValueError('the summary of the experiments needs every one of '
                         f'{", ".join(EXPERIMENT_IDS)}; ran: {", ".join(result.ran) or "none"}')
    runs = scorecard.Runs(result.ran)
    out = {}

    def put(key, value, unit, what):
        out[key] = Value(value, unit, what)

    held = [c for c in result.claims if c.holds]
    put('claims_held', len(held), '', f'claims of the scorecard that hold on {result.preset}')
    put('claims_total', len(result.claims), '', 'claims of the scorecard')
    put('claims_failing', [c.claim.id for c in result.claims if not c.holds], '',
        'the ids of the claims that do not hold')
    put('claims', [{'claim': c.claim.id, 'reading': c.claim.reading,
                    'measured': c.reading.measured, 'holds': c.holds,
                    'margin': c.reading.margin} for c in result.claims], '',
        'per claim: the reading tested, what was measured, whether it holds, signed margin')
    _e0_e1(runs, put)
    _e2_e3(runs, put)
    _e4_e5(runs, put)
    return out


#: What the summary names of a run's metrics (``metrics.evaluate``): name -> (the metric,
#: unit, what it is).
RUN_METRICS = {
    'contact_losses': ('contact_losses', '', 'contact losses'),
    'relief_fraction': ('relief_fraction', '', 'fraction of the run at a relief pressure'),
    'settling_time_max': ('settling_time_max', 's',
                          'longest settling time of a plateau (None: one never settles)'),
    'overshoot_max_pct': ('overshoot_max_pct', '%', 'largest overshoot of a plateau'),
    'first_overshoot_pct': ('first_overshoot_pct', '%',
                            'overshoot of the first 200 N step (the first impact)'),
    'steady_rms_max': ('steady_rms_max', 'N', 'largest steady RMS error of a plateau'),
    'oscillation_max': ('oscillation_max', 'N',
                        'largest steady oscillation (half peak-to-peak)'),
    'oscillation_frequency': ('frequency', 'Hz', 'frequency of the plateau that oscillates most'),
}
#: What the summary names of the scorecard's readings of a step run: name -> (reading, unit,
#: what it is); each over the 500 N steps (every plateau after the first).
RUN_READINGS = {
    'settling_times': (scorecard.settling_times, 's', 'settling time of each 500 N step'),
    'settling_time_mean': (lambda *a: scorecard.mean_nan(scorecard.settling_times(*a)), 's',
                           'mean settling time of the 500 N steps (None: one never settles)'),
    'swing': (scorecard.swing, 'N', 'RMS error about the target once reached, 500 N steps'),
    'band_crossings': (scorecard.band_crossings, '',
                       'settling-band crossings per 500 N step (mean)'),
    'tracking_error': (scorecard.tracking_error, 'N',
                       'RMS error from the deadtime after each 500 N step to its end'),
}


def _put_run(put, runs, key, exp_id, label, metrics=(), readings=()):
    """Put the ``metrics`` and ``readings`` of run ``label`` of ``exp_id`` as ``key_<name>``."""
    m = runs.metrics(exp_id, label)
    for name in metrics:
        metric, unit, what = RUN_METRICS[name]
        put(f'{key}_{name}', m[metric], unit, f'{exp_id} {label}: {what}')
    for name in readings:
        read, unit, what = RUN_READINGS[name]
        put(f'{key}_{name}', read(runs, exp_id, label), unit, f'{exp_id} {label}: {what}')


def _e0_e1(runs, put):
    for tag, label in (('u_minus', 'u=-1'), ('u_plus', 'u=+1')):
        delays = runs.metrics('E0', label)['onset_delays']
        put(f'e0_{tag}_onset_delay', delays[0] if delays else math.nan, 's',
            f'E0 {label}: motion onset after the command step')
    for env in ('rubber', 'steel'):
        _put_run(put, runs, f'e1_{env}', 'E1', env,
                 ('contact_losses', 'settling_time_max', 'steady_rms_max', 'oscillation_max',
                  'oscillation_frequency'), ('settling_times',))
        put(f'e1_{env}_position_swing', scorecard.position_swing(runs, env), 'mm',
            f'E1 {env}: rod position change between the 700 N and 200 N plateaus')


def _e2_e3(runs, put):
    for tag, label in E2_LABELS.items():
        _put_run(put, runs, f'e2_{tag}', 'E2', label,
                 ('contact_losses', 'settling_time_max', 'overshoot_max_pct', 'oscillation_max'),
                 ('settling_time_mean',))
    for tag, label in E3_LABELS.items():
        _put_run(put, runs, f'e3_{tag}', 'E3', label,
                 ('contact_losses', 'relief_fraction', 'first_overshoot_pct', 'steady_rms_max'),
                 ('settling_time_mean', 'swing', 'band_crossings'))
        plateaus = runs.plateaus('E3', label)
        put(f'e3_{tag}_steady_rms', [p['steady_rms'] for p in plateaus], 'N',
            f'E3 {label}: steady RMS error of each of the four plateaus')
        put(f'e3_{tag}_steady_bias_200n_first', plateaus[0]['steady_bias'], 'N',
            f'E3 {label}: steady bias of the first 200 N plateau (2-7 s)')
        put(f'e3_{tag}_steady_bias_200n_second', plateaus[2]['steady_bias'], 'N',
            f'E3 {label}: steady bias of the 200 N plateau after the step down (12-17 s)')
        put(f'e3_{tag}_settling_time_step_down', plateaus[2]['settling_time'], 's',
            f'E3 {label}: settling time of the step down to 200 N (None: never)')


def _e4_e5(runs, put):
    for td, estimates in scorecard.E4_ESTIMATES.items():
        for est in estimates:
            label = scorecard.e4_label(td, est)
            tag = f'e4_td_{_tag(td)}_est_{est:.1f}'.replace('.', 'p')
            _put_run(put, runs, tag, 'E4', label, ('contact_losses',),
                     ('tracking_error', 'swing'))
            put(f'{tag}_bias_200n', scorecard.low_plateau_bias(runs, td, est), 'N',
                f'E4 {label}: steady |bias| of the 200 N plateau (12-17 s)')
        best = min(estimates, key=lambda e: scorecard.tracking_error(
            runs, 'E4', scorecard.e4_label(td, e)))
        put(f'e4_td_{_tag(td)}_best_estimate', best, 's',
            f'E4 T_d = {td:g} s: the T^_d with the smallest tracking error')
    for tag, label in E5_LABELS.items():
        _put_run(put, runs, tag, 'E5', label, ('contact_losses', 'relief_fraction'))
        cycles = runs.metrics('E5', label)['chirp']
        gains, phases = [c['gain'] for c in cycles], [c['phase_deg'] for c in cycles]
        put(f'{tag}_gain_range', [min(gains), max(gains)], '',
            f'E5 {label}: smallest and largest gain |F|/|F_d| of a chirp cycle')
        put(f'{tag}_phase_min', min(phases), 'deg',
            f'E5 {label}: the most lagging phase of a chirp cycle')
        put(f'{tag}_phase_max', max(phases), 'deg',
            f'E5 {label}: the least lagging phase of a chirp cycle')
        for freq in SUMMARY_CHIRP_FREQUENCIES:
            c = _nearest_cycle(cycles, freq)
            put(f'{tag}_gain_{_tag(freq)}hz', c['gain'], '',
                f'E5 {label}: gain of the chirp cycle nearest {freq:g} Hz')
            put(f'{tag}_phase_{_tag(freq)}hz', c['phase_deg'], 'deg',
                f'E5 {label}: phase of the chirp cycle nearest {freq:g} Hz')


def _scorecard_table(values):
    """Return the scorecard's table (claim, reading, measured, holds) of a study's values."""
    rows = [(c['claim'], c['reading'], c['measured'], 'yes' if c['holds'] else '**no**')
            for c in values['claims']]
    return markdown_table(('claim', 'reading (tested)', 'measured on `paper_lab`', 'holds'),
                          rows)


#: The blocks of the docs rendered from this module's study results (``tools.docs``).
DOC_BLOCKS = {'scorecard-table': ('experiments', _scorecard_table)}
