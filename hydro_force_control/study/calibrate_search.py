"""
Calibration search: the plant's uncertain physical parameters against the paper's claims.

A candidate is a set of values for the dimensions of a :data:`SPACE` (plant fields, some per
environment), applied on top of a base preset to every run of the experiment files; it is scored
with :mod:`hydro_force_control.study.scorecard` (claims held first, then the sum of the margins).
The controller is never touched: it keeps the paper's model (Table 1) in every candidate.

The search is deterministic and resumable. Generation 0 is the base preset itself and the
:data:`SEEDS` (starting points argued from the physics, each a few values on top of the base);
generation 1 a Latin-hypercube sample of the space; every later generation perturbs the best
candidates of the generations before it (a few dimensions at a time, with a shrinking step).
Each candidate's record goes to a JSON-lines log as soon as it is done, and a restart with the
same log re-derives every generation from the records and evaluates only what is missing, so an
interrupted or budget-limited search continues where it stopped and gives the same candidates
as an uninterrupted one. Experiments are run in stages (cheap ones first); a candidate that already
fails more claims than the best of the earlier generations plus ``slack`` is not run further
(its remaining claims count as failing), which is what makes a budget of minutes useful.

``python -m hydro_force_control.tools.experiments calibrate --minutes 30 --out DIR``
(``tools.calibrate``) runs it on up to two worker processes; :mod:`.calibrate_report` writes
``DIR/calibration.md`` from the log: the space with the reason for each range, the budget
spent, the best candidates and the trade-off between claims. ``--sweep NAME=V1,V2,...`` scores
the base preset along one parameter instead (:func:`sweep`: every claim, no pruning): the
direct evidence of which claims pull a parameter which way. :mod:`.calibrate` turns the
committed log and sweep into the named results the docs quote.
"""

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
import json
import math
from pathlib import Path
import time
from typing import Tuple

from hydro_force_control.sim.plant import PlantParams
from hydro_force_control.study.experiments import (experiment_path, load_experiment,
                                                   run_experiment)
from hydro_force_control.study.scorecard import CLAIMS, score
import numpy as np

LOG_VERSION = 1


@dataclass(frozen=True)
class Dimension:
    """
    One searched parameter: a ``PlantParams`` field, or ``'<environment>.<field>'``.

    ``lo`` .. ``hi`` is the physically justified range (``reason`` says why), searched on a
    logarithmic scale when ``log`` is true.
    """

    name: str
    lo: float
    hi: float
    log: bool
    reason: str

    def value(self, x):
        """Return the value at the normalised coordinate ``x`` in [0, 1]."""
        x = min(1.0, max(0.0, float(x)))
        if self.log:
            return float(math.exp(math.log(self.lo) + x * (math.log(self.hi) - math.log(self.lo))))
        return float(self.lo + x * (self.hi - self.lo))

    def coordinate(self, value):
        """Return the normalised coordinate of ``value`` (clipped into the range)."""
        value = min(self.hi, max(self.lo, float(value)))
        if self.log:
            return (math.log(value) - math.log(self.lo)) / (math.log(self.hi) - math.log(self.lo))
        return (value - self.lo) / (self.hi - self.lo)


# The uncertain physics of the rig (32/18 mm cylinder, 2 MPa constant-flow supply, pilot-operated
# proportional valve, rubber block / steel plate), each range with its physical reason.
SPACE = (
    Dimension('flow_gain', 0.2, 1.0, False,
              'delivered / nominal flow at the smallest openings: notched metering edges, '
              'overlap compensated by the amplifier and spool leakage make the first percent of '
              'stroke meter less than the full-area law; 1 is the data-sheet law'),
    Dimension('flow_gain_knee', 0.002, 1.0, True,
              'end of the metering-notch region: the main land edge of a notched spool opens '
              'after a few tenths of a percent to a few percent of stroke (1: a gain that '
              'ramps over the whole stroke)'),
    Dimension('flow_gain_at_knee', 0.2, 1.0, False,
              'delivered / nominal flow once the land edge is open (then linear to the '
              'data-sheet area at full stroke)'),
    Dimension('spool_dead_zone', 0.0, 0.004, False,
              "residual overlap left by the amplifier's dead-band compensation (a few tenths "
              'of a percent)'),
    Dimension('spool_natural_frequency', 10.0, 40.0, False,
              'small-signal bandwidth of a pilot-operated proportional valve (-90 deg at '
              '10-40 Hz in catalogues)'),
    Dimension('transport_delay', 0.005, 0.025, False,
              'PC output, amplifier and pilot-stage latency; with the spool lag it must keep the '
              "paper's ~0.03 s from command to motion (E0)"),
    Dimension('coulomb_friction', 20.0, 150.0, False,
              'seal friction of a 32 mm cylinder at up to 2 MPa'),
    Dimension('friction_smoothing_velocity', 5e-4, 1e-2, True,
              'velocity scale of the pre-sliding regime of the seals (elastic seal lip and '
              'lubricating film below a few mm/s)'),
    Dimension('viscosity', 100.0, 1000.0, False, 'viscous friction of seals and guides'),
    Dimension('air_fraction', 1e-3, 3e-2, True,
              'undissolved air in a laboratory circuit (0.1 % bled well, a few % poorly)'),
    Dimension('hose_bulk_modulus', 2e8, 1.5e9, True,
              'wall and hose compliance lumped over the chamber volume (flexible hoses hold a '
              'good part of the 1e-4 m^3 dead volumes)'),
    Dimension('rubber.environment_stiffness', 4e5, 6e5, False,
              "static stiffness of the rubber block around the paper's 5e5 N/m estimate"),
    Dimension('rubber.environment_damping', 200.0, 3000.0, True,
              'Shore A50 rubber, loss factor 0.1-0.3 at 1-10 Hz: B = eta K / omega'),
    Dimension('rubber.environment_relaxation_stiffness', 1.0, 5e5, True,
              'rubber is stiffer at 1-10 Hz than statically (up to ~2x for a filled A50 '
              'compound): the extra stiffness relaxes away (Maxwell branch)'),
    Dimension('rubber.environment_relaxation_time', 0.02, 2.0, True,
              'relaxation time of that branch (rubber relaxes over tenths of a second to '
              'seconds)'),
    Dimension('steel.environment_stiffness', 8e5, 1.25e6, False,
              'effective stiffness of plate, fixture and frame, around 1e6 N/m from the '
              "paper's 0.5 mm position change"),
    Dimension('steel.environment_damping', 100.0, 2000.0, True,
              'structural damping of plate, fixture and frame'),
    Dimension('pressure_sensor_time_constant', 0.0, 0.005, False,
              'pressure transducer and its amplifier / anti-alias filter (0-5 ms)'),
)

# Starting points (generation 0, with the base preset), each argued from the physics.
SEEDS = (
    # A uniform flow deficit of 0.6 with smoother pre-sliding friction: the stabilizer's pulses
    # then deliver most of what its energy window counts.
    (('flow_gain', 0.6), ('flow_gain_at_knee', 0.6), ('friction_smoothing_velocity', 0.005)),
    # Notched spool (0.35 near null, 0.85 past 0.8 % of stroke), softer lines, viscoelastic
    # rubber: low small-signal gain for B_x = 5e4, full pulses for the stabilizer, E1 ringing.
    (('flow_gain', 0.35), ('flow_gain_knee', 0.008), ('flow_gain_at_knee', 0.85),
     ('friction_smoothing_velocity', 0.005), ('air_fraction', 0.01),
     ('hose_bulk_modulus', 5e8), ('rubber.environment_relaxation_stiffness', 3e5),
     ('rubber.environment_relaxation_time', 0.1)),
    # The same with softer lines still (W ~ 1e6 N/m, so the steel loop is as soft as rubber's).
    (('flow_gain', 0.35), ('flow_gain_knee', 0.012), ('flow_gain_at_knee', 0.8),
     ('friction_smoothing_velocity', 0.005), ('air_fraction', 0.015),
     ('hose_bulk_modulus', 3e8), ('rubber.environment_relaxation_stiffness', 3e5),
     ('rubber.environment_relaxation_time', 0.1)),
    # The base with a viscoelastic rubber only.
    (('rubber.environment_relaxation_stiffness', 3e5),
     ('rubber.environment_relaxation_time', 0.1)),
)

# --quick: two dimensions, the cheapest experiments (a few seconds; exercised by the tests).
QUICK_SPACE = tuple(d for d in SPACE if d.name in ('flow_gain', 'friction_smoothing_velocity'))
STAGES = (('E0', 'E1'), ('E2', 'E3'), ('E4',), ('E5',))
QUICK_STAGES = (('E0', 'E1'),)


@dataclass(frozen=True)
class Settings:
    """What to search: the space, the base preset, the stages, the generation sizes and seed."""

    space: Tuple[Dimension, ...] = SPACE
    base: str = 'paper_lab'
    stages: Tuple[Tuple[str, ...], ...] = STAGES
    seed: int = 1
    first_generation: int = 8       # Latin-hypercube samples (generation 1)
    parents: int = 4                # best candidates perturbed in each later generation
    children: int = 3               # perturbations of each parent
    step: float = 0.1               # perturbation std in normalised coordinates ...
    step_decay: float = 0.85        # ... times this per generation ...
    min_step: float = 0.03          # ... but at least this
    slack: int = 1                  # stop a candidate failing > best + slack claims
    seeds: Tuple[Tuple[Tuple[str, float], ...], ...] = SEEDS   # extra starting points (gen 0)

    def header(self):
        """Return the log header: everything that determines the candidates."""
        return {'kind': 'header', 'version': LOG_VERSION, 'base': self.base, 'seed': self.seed,
                'space': [[d.name, d.lo, d.hi, d.log] for d in self.space],
                'stages': [list(s) for s in self.stages],
                'first_generation': self.first_generation, 'parents': self.parents,
                'children': self.children, 'step': self.step, 'step_decay': self.step_decay,
                'min_step': self.min_step, 'slack': self.slack,
                'seeds': [dict(seed) for seed in self.seeds]}


QUICK = Settings(space=QUICK_SPACE, stages=QUICK_STAGES, seeds=(), first_generation=2, parents=1,
                 children=1)


# ---------------------------------------------------------------- candidates
def split(values):
    """Return ``(common, per_environment)`` plant overrides of a candidate's values."""
    common, per_env = {}, {}
    for name, value in values.items():
        if '.' in name:
            env, field = name.split('.', 1)
            per_env.setdefault(env, {})[field] = value
        else:
            common[name] = value
    return common, per_env


def base_values(settings):
    """Return the base preset's own values of the searched dimensions."""
    out = {}
    for d in settings.space:
        env, field = d.name.split('.', 1) if '.' in d.name else ('rubber', d.name)
        out[d.name] = float(getattr(PlantParams.preset(settings.base, environment=env), field))
    return out


def plant_for(settings, values, environment):
    """
    Return the ``PlantParams`` of a candidate on ``environment``.

    A searched Coulomb level carries the Stribeck peak with it (no hump, as in the presets).
    """
    common, per_env = split(values)
    if 'coulomb_friction' in common and 'stribeck_friction' not in common:
        common['stribeck_friction'] = common['coulomb_friction']
    return PlantParams.preset(settings.base, environment=environment,
                              **{**common, **per_env.get(environment, {})})


def _values(settings, coords):
    return {d.name: d.value(x) for d, x in zip(settings.space, coords)}


def _coords(settings, values):
    return [d.coordinate(values[d.name]) for d in settings.space]


def latin_hypercube(n, dims, rng):
    """Return an ``n x dims`` Latin-hypercube sample of the unit cube."""
    u = (rng.permuted(np.tile(np.arange(n), (dims, 1)), axis=1).T + rng.random((n, dims))) / n
    return u


def generation(settings, g, records):
    """
    Return the candidates (value dicts) of generation ``g``.

    Later generations depend only on the records of earlier generations (and the seed), so the
    search is reproducible from its log.
    """
    if g == 0:
        base = base_values(settings)
        return [base] + [{**base, **dict(seed)} for seed in settings.seeds]
    rng = np.random.default_rng([settings.seed, g])
    dims = len(settings.space)
    if g == 1:
        return [_values(settings, row)
                for row in latin_hypercube(settings.first_generation, dims, rng)]
    earlier = [r for r in records if r['generation'] < g]
    parents = sorted(earlier, key=rank_key, reverse=True)[:settings.parents]
    sigma = max(settings.min_step, settings.step * settings.step_decay ** (g - 2))
    out = []
    for parent in parents:
        x0 = np.array(_coords(settings, parent['values']))
        for _ in range(settings.children):
            x = x0.copy()
            k = int(rng.integers(1, min(4, dims) + 1))
            for i in rng.choice(dims, size=k, replace=False):
                x[i] = min(1.0, max(0.0, x[i] + rng.normal(0.0, sigma)))
            out.append(_values(settings, x))
    return out


def rank_key(record):
    """Return the ranking key of a record: claims held, then the sum of the margins."""
    return (record['held'], record['margin'])


def prune_limit(settings, g, records):
    """Return the failure count above which a generation-``g`` candidate is not run on."""
    earlier = [r for r in records if r['generation'] < g and r['complete']]
    if not earlier:
        return math.inf
    return min(r['failed'] for r in earlier) + settings.slack


# ---------------------------------------------------------------- evaluation
_EXPERIMENTS = {}


def _experiment(exp_id):
    if exp_id not in _EXPERIMENTS:
        _EXPERIMENTS[exp_id] = load_experiment(experiment_path(exp_id))
    return _EXPERIMENTS[exp_id]


def candidate_runs(settings, values, exp_id, labels=None):
    """
    Return the ``(label, Scenario)`` runs of experiment ``exp_id`` on a candidate plant.

    ``labels`` keeps only those runs (in the file's order); an unknown one is a ``ValueError``.
    """
    experiment = _experiment(exp_id)
    if labels is not None:
        unknown = sorted(set(labels) - {label for label, _ in experiment.runs})
        if unknown:
            raise ValueError(f'{exp_id} has no run {unknown[0]!r}')
    return tuple((label, replace(s, plant=plant_for(settings, values, s.plant.environment)))
                 for label, s in experiment.runs if labels is None or label in labels)


def run_candidate(settings, values, exp_ids, jobs=1):
    """Run the experiments ``exp_ids`` on a candidate plant; return ``{id: [RunResult]}``."""
    return {exp_id: run_experiment(replace(_experiment(exp_id),
                                           runs=candidate_runs(settings, values, exp_id)),
                                   jobs=jobs)
            for exp_id in exp_ids}


def evaluate_candidate(settings, values, limit=math.inf):
    """
    Score a candidate stage by stage; return its record (a JSON-able dict, no traces).

    After each stage the claims of the experiments run so far are scored; when more than
    ``limit`` fail, the later stages are skipped and their claims count as failing.
    """
    t0 = time.perf_counter()
    results, claims, stages_run, error = {}, {}, 0, None
    for stage in settings.stages:
        try:
            results.update(run_candidate(settings, values, stage))
        except ValueError as exc:          # an invalid combination: every claim fails
            error = str(exc)
            break
        stages_run += 1
        claims = {r.claim.id: [r.holds, r.reading.margin, r.reading.measured]
                  for r in score(results)}
        if sum(1 for c in claims.values() if not c[0]) > limit:
            break
    stage_ids = {e for stage in settings.stages for e in stage}
    wanted = [c.id for c in CLAIMS if set(c.experiments) <= stage_ids]
    held = sum(1 for c in claims.values() if c[0])
    margin = sum(claims[i][1] if i in claims else -1.0 for i in wanted)
    return {'values': values, 'claims': claims, 'held': held, 'total': len(wanted),
            'failed': len(wanted) - held, 'margin': margin,
            'complete': stages_run == len(settings.stages), 'stages_run': stages_run,
            'error': error, 'wall_time': time.perf_counter() - t0}


def _evaluate_job(job):
    settings, values, limit = job
    return evaluate_candidate(settings, values, limit)


# ---------------------------------------------------------------- the log
def read_log(path, settings):
    """Return the records of a log written for ``settings`` (``[]`` if it does not exist)."""
    path = Path(path)
    if not path.exists():
        return []
    lines = json_lines(path)
    if not lines or not isinstance(lines[0], dict) or lines[0].get('kind') != 'header':
        raise ValueError(f'{path}: not a calibration log (no header line)')
    if lines[0] != settings.header():
        raise ValueError(f'{path}: written for a different search (space, base, seed or '
                         'stages differ); use another --log')
    return [r for r in lines[1:] if r.get('kind') == 'candidate']


def json_lines(path):
    """Return the JSON values of the non-blank lines of ``path``; ``ValueError`` on a bad one."""
    out = []
    for i, line in enumerate(Path(path).read_text().splitlines()):
        if line.strip():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise ValueError(f'{path}:{i + 1}: not JSON ({exc.msg})') from None
    return out


def _append(path, record):
    with open(path, 'a') as fh:
        fh.write(json.dumps(record, sort_keys=True) + '\n')
        fh.flush()


def search(settings, log_path, minutes=30.0, max_candidates=None, jobs=2, progress=None):
    """
    Run (or continue) the search until ``minutes`` of wall time or ``max_candidates`` in all.

    Returns the list of records in the log. ``progress(record, best, elapsed)`` is called as
    candidates finish.
    """
    log_path = Path(log_path)
    log_path.parent.mkdir(parents=True, exist_ok=True)
    records = read_log(log_path, settings)
    if not log_path.exists() or not log_path.read_text().strip():
        log_path.write_text(json.dumps(settings.header(), sort_keys=True) + '\n')
    t0 = time.perf_counter()

    def budget_left():
        return time.perf_counter() - t0 <= 60.0 * minutes

    pool = ProcessPoolExecutor(max_workers=jobs) if jobs > 1 else None
    try:
        g = 0
        while budget_left():
            candidates = generation(settings, g, records)
            done = {r['index'] for r in records if r['generation'] == g}
            todo = [(j, v) for j, v in enumerate(candidates) if j not in done]
            if max_candidates is not None:
                todo = todo[:max(0, max_candidates - len(records))]
            if not todo:
                if len(done) < len(candidates):
                    break                       # max_candidates reached
                g += 1
                continue
            limit = prune_limit(settings, g, records)
            work = [(settings, v, limit) for _, v in todo]
            finished = 0
            for (j, _), record in zip(todo, _run_jobs(pool, jobs, work, budget_left)):
                record.update(kind='candidate', generation=g, index=j)
                _append(log_path, record)
                records.append(record)
                finished += 1
                if progress:
                    progress(record, max(records, key=rank_key), time.perf_counter() - t0)
            if finished < len(todo):
                break                           # out of time: the log resumes here
            g += 1
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return records


def _run_jobs(pool, jobs, work, budget_left):
    # Results in order; at most ``jobs`` in flight, and nothing new once the budget is spent.
    if pool is None:
        for job in work:
            if not budget_left():
                return
            yield _evaluate_job(job)
        return
    it = iter(work)
    pending = [pool.submit(_evaluate_job, job) for job in (next(it, None) for _ in range(jobs))
               if job is not None]
    while pending:
        result = pending.pop(0).result()
        if budget_left():
            job = next(it, None)
            if job is not None:
                pending.append(pool.submit(_evaluate_job, job))
        yield result


# ---------------------------------------------------------------- one-dimensional sweeps
def parse_assignment(text, settings):
    """Return ``(name, [values])`` of ``NAME=v1,v2,...`` (a plant field or 'env.field')."""
    name, sep, values = text.partition('=')
    name = name.strip()
    if not sep or not values.strip():
        raise ValueError(f'expected NAME=VALUE[,VALUE...], got {text!r}')
    env, field = name.split('.', 1) if '.' in name else ('rubber', name)
    try:
        current = getattr(PlantParams.preset(settings.base, environment=env), field)
    except (AttributeError, ValueError):
        raise ValueError(f'{name!r} is not a plant field (or environment.field)') from None
    if not isinstance(current, float):
        raise ValueError(f'{name!r} is not a numeric plant field')
    try:
        numbers = [float(v) for v in values.split(',')]
    except ValueError:
        raise ValueError(f'{name}: values must be numbers, got {values!r}') from None
    return name, numbers


def sweep(settings, name, values, fixed=None, jobs=2, progress=None):
    """
    Score the base preset (with ``fixed`` values) at each of ``values`` of ``name``.

    Every candidate runs every stage (no pruning). Returns the records in order.
    """
    point = dict(fixed or {})
    work = [(settings, {**point, name: v}, math.inf) for v in values]
    pool = ProcessPoolExecutor(max_workers=jobs) if jobs > 1 and len(work) > 1 else None
    try:
        records = []
        for value, record in zip(values, _run_jobs(pool, jobs, work, lambda: True)):
            record.update(kind='sweep', name=name, value=value)
            records.append(record)
            if progress:
                progress(record)
        return records
    finally:
        if pool is not None:
            pool.shutdown()
