"""
The first-contact study's cases and runs: the grid, the scenarios and the metrics of one run.

``config/first_contact.yaml`` names every controller and the grid ``T_d x environment x first
target x approach gap`` (one step from 0 N at ``start_time``, held to the end); the recommended
controller (the first-contact guard with both estimates) runs again with wrong priors (``K^_r``
and ``T^_d`` times the factors of ``priors``). Per run :func:`run_metrics` measures the
first-impact peak ``max f / f_d``, contact losses, the time to 90 % of the target, the settling
time and the steady error (RMS over the last ``STEADY_WINDOW``), the share of the approach spent
in the retreat branch of (36c), and the estimates' errors and convergence times. Runs go to at
most ``jobs`` worker processes at a lower priority (``nice``). Nothing here is tuned per case.
"""

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
import math
import os
import re
import time
from typing import Optional, Tuple

from hydro_force_control.resources import config_dir
from hydro_force_control.sim.plant import PlantParams
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.sim.simulation import simulate
from hydro_force_control.study.metrics import contact_losses, plateau_metrics
from hydro_force_control.yamlio import load_study_file
import numpy as np

CONFIG_PATH = config_dir() / 'first_contact.yaml'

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


def tag(x):
    """
    Return a key fragment of a label or a number (``study.results`` keys).

    ``'guard + estimation'`` -> ``'guard_estimation'``, ``'eq. (36)'`` -> ``'eq_36'``,
    ``0.3`` -> ``'0p3'``, ``4.0`` -> ``'4'``.
    """
    if isinstance(x, str):
        return re.sub(r'[^a-z0-9]+', '_', x.lower()).strip('_')
    return f'{float(x):g}'.replace('.', 'p').replace('-', 'm')


def gap_tag(gap):
    """Return ``'gap_0p2mm'`` for a gap of 0.0002 m."""
    return f'gap_{tag(round(1e3 * gap, 6))}mm'


def prior_tag(prior):
    """Return ``'stiffness_x4'`` or ``'deadtime_x0p5'`` for a prior error."""
    return f'{prior[0]}_x{tag(prior[1])}'


# ---------------------------------------------------------------- the set of runs
def load_config(path=CONFIG_PATH, quick=False):
    """Read the study file; with ``quick`` its ``quick`` mapping replaces top-level keys."""
    spec = load_study_file(path, ('preset', 'controllers', 'reference', 'recommended', 'base',
                                  'deadtimes', 'environments', 'targets', 'gaps', 'priors',
                                  'duration'), quick)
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


def nominal(results, controller):
    """Return ``{case id: metrics}`` of ``controller`` with the true priors."""
    return {c.case_id: r.metrics for c, r in results.values()
            if c.controller == controller and c.prior is None}


def case_ids(results):
    """Return the case ids of ``results`` in their order."""
    return list(dict.fromkeys(c.case_id for c, _ in results.values()))


def controllers(results):
    """Return the controllers of ``results`` that ran with the true priors, in their order."""
    return list(dict.fromkeys(c.controller for c, _ in results.values() if c.prior is None))
