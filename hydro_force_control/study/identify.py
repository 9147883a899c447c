"""
The identification goals over random plants: how well ``identify`` recovers a known plant.

Each plant (:func:`random_plant`, from ``paper_lab`` on rubber over :data:`RANDOM_RANGES`)
runs the identification (``config/scenarios/identify.yaml``) in ``simulate()``;
:func:`hydro_force_control.identification.identify` fits it, and :func:`evaluate_plant`
compares the fit with truths computed without the fits (the plant's documented spool and
valve laws, its steady speeds, its stiffness) and runs the closed loop with the identified
``controller.yaml`` against the same rule given the true values (and, for reference, the
shipped data-sheet controller). :data:`GOALS` are the issue's goals.

``experiments identify-goals --plants 20 --seed 0`` (``tools/identify_goals.py``) prints the
table; :func:`doc_run` and :func:`summary` are the study ``identify`` of
``study.results`` (``docs/results/identify.json``), and :data:`DOC_BLOCKS` renders the table
of docs/identify.md from it.
"""

from dataclasses import replace
import math

from hydro_force_control.controller import ControllerParams
from hydro_force_control.hydraulics import ActuatorParams, QuasiStaticModel
from hydro_force_control.identification import identify, model_speed, RunData
from hydro_force_control.identified_controller import tuned_controller
from hydro_force_control.study.results import Value
from hydro_force_control.text import markdown_table
import numpy as np

# --------------------------------------------------------------------------- the plants
#: The ranges of the issue's goals: flow gain, transport delay (s), software deadtime (s),
#: contact stiffness (N/m, log-uniform), Coulomb friction (N), entrained air.
RANDOM_RANGES = {'flow_gain': (0.2, 1.0), 'transport_delay': (0.01, 0.1),
                 'software_deadtime': (0.0, 0.6), 'environment_stiffness': (1e5, 2e6),
                 'coulomb_friction': (0.0, 100.0), 'air_fraction': (0.0, 0.02)}


def random_plant(rng, base=None, period=0.01):
    """
    Return ``(PlantParams, software deadtime s)`` drawn from :data:`RANDOM_RANGES`.

    ``base`` (default the ``paper_lab`` preset on rubber) supplies every other field; the
    Stribeck peak equals the Coulomb level (no hump), the software deadtime is a whole number
    of ``period`` (the offline loop delays by samples), the sensor noise gets its own seed.
    """
    from hydro_force_control.sim.plant import PlantParams
    r = RANDOM_RANGES
    base = base if base is not None else PlantParams.preset('paper_lab', environment='rubber')
    friction = float(rng.uniform(*r['coulomb_friction']))
    lo, hi = np.log(r['environment_stiffness'])
    plant = replace(base, flow_gain=float(rng.uniform(*r['flow_gain'])),
                    transport_delay=float(rng.uniform(*r['transport_delay'])),
                    environment_stiffness=float(np.exp(rng.uniform(lo, hi))),
                    coulomb_friction=friction, stribeck_friction=friction,
                    air_fraction=float(rng.uniform(*r['air_fraction'])),
                    noise_seed=int(rng.integers(0, 2 ** 31)))
    software = round(float(rng.uniform(*r['software_deadtime'])) / period) * period
    return plant, software


def valve_deadtime(plant, amplitude, step=2e-5, duration=0.5):
    """
    Return the true delay (s) of the plant's valve flow after a command step to ``amplitude``.

    The transport delay plus the mean delay of the effective opening ``w(x(t))`` while the
    spool ``x`` follows its second-order lag to the step (``PlantParams``' documented laws:
    dead zone, then the flow-gain shape): ``int (1 - w(t) / w_end) dt``. The oil, the mass and
    the friction make the rod's motion lag a little more or less than the flow (the fitted
    ``T_d`` measures the motion).
    """
    wn = 2.0 * math.pi * plant.spool_natural_frequency
    zeta, dz = plant.spool_damping, plant.spool_dead_zone
    g, knee = plant.flow_gain, plant.flow_gain_knee
    target = min(abs(amplitude), 1.0)

    def opening(x):
        w = abs(x)
        if w <= dz:
            return 0.0
        wd = (w - dz) / (1.0 - dz)
        return wd * (g + (1.0 - g) * min(1.0, wd / knee))

    final = opening(target)
    if final <= 0.0:
        return math.inf
    x = xd = 0.0
    lag = 0.0
    for _ in range(int(duration / step)):
        # Semi-implicit Euler of x'' = wn^2 (u - x) - 2 zeta wn x' (the plant's spool).
        xd += step * (wn * wn * (target - x) - 2.0 * zeta * wn * xd)
        x = min(max(x + step * xd, -1.0), 1.0)
        lag += step * (1.0 - opening(x) / final)
    return plant.transport_delay + lag


def true_deadtime(plant, software, amplitudes):
    """Return the true ``T_d`` (s): software + the valve's mean delay over ``amplitudes``."""
    return software + float(np.mean([valve_deadtime(plant, a) for a in amplitudes]))


def true_actuator(plant):
    """Return the plant's valve as the model's ``ActuatorParams`` (the true flow-gain shape)."""
    return replace(plant.actuator, flow_gain=plant.flow_gain,
                   flow_gain_knee=plant.flow_gain_knee)


def steady_speed(plant, u, duration=0.4):
    """
    Return ``(v, f)``: the plant's steady speed (m/s) and force (N) at a constant opening ``u``.

    In free space from rest at mid-stroke, noise-free, the mean over the last 0.1 s.
    """
    from hydro_force_control.sim.plant import HydraulicPlant
    start = 0.5 * plant.stroke
    p = HydraulicPlant(replace(plant, environment='free', pressure_noise_std=0.0,
                               initial_position=start, contact_position=plant.stroke))
    p.advance(0.0, 0.1)
    p.advance(u, plant.transport_delay + duration - 0.1)
    x0, forces = p.truth().position, []
    for _ in range(10):
        p.advance(u, 0.01)
        forces.append(p.truth().hydraulic_force)
    return (p.truth().position - x0) / 0.1, float(np.mean(forces))


#: The openings at which the goal compares the identified flow with the plant's (|u| <= 0.1).
FLOW_CHECK = (-0.1, -0.05, -0.02, 0.02, 0.05, 0.1)


def flow_errors(actuator, plant, openings=FLOW_CHECK):
    """Return ``{u: Lambda(u, f) / v_true - 1}`` of the model ``actuator`` on ``plant``."""
    model = QuasiStaticModel(actuator)
    out = {}
    for u in openings:
        v, f = steady_speed(plant, u)
        out[u] = model_speed(model, u, f) / v - 1.0
    return out


#: The closed loop of the goal: E3's levels (200 and 700 N) with 10 s plateaus, long enough
#: for every tuned loop to settle, so that the last 2 s of each measure the steady error.
CLOSED_LOOP_LEVELS = (0.0, 200.0, 700.0, 200.0, 700.0)
CLOSED_LOOP_TIMES = (0.0, 2.0, 12.0, 22.0, 32.0)
CLOSED_LOOP_DURATION = 42.0


def closed_loop_scenario(plant, software, controller, actuator, name='closed loop'):
    """Return the goal's step profile (:data:`CLOSED_LOOP_LEVELS`) on ``plant``."""
    from hydro_force_control.sim.scenario import Scenario
    from hydro_force_control.target import TargetProfile
    return Scenario(controller=controller, plant=plant, deadtime=software, actuator=actuator,
                    target=TargetProfile.steps(list(CLOSED_LOOP_LEVELS),
                                               list(CLOSED_LOOP_TIMES)),
                    start_time=2.0, duration=CLOSED_LOOP_DURATION, name=name)


def identification_scenario(plant, software, base=None):
    """Return the identification run (``config/scenarios/identify.yaml``) on ``plant``."""
    from hydro_force_control.resources import config_dir
    from hydro_force_control.sim.scenario import Scenario
    base = base if base is not None else Scenario.from_yaml(
        config_dir() / 'scenarios' / 'identify.yaml')
    return replace(base, plant=plant, deadtime=software)


def evaluate_plant(plant, software, base=None):
    """
    Identify ``plant`` from a simulated run and compare with the truth; return the figures.

    Keys: the true and identified ``T_d``, ``K_r`` and their relative errors, the flow errors
    at :data:`FLOW_CHECK`, the mass, the identification run's duration (to its last command)
    and whether it reached a relief or an end stop (``p <= 0`` or ``p >= stroke``); and the
    closed loop (E3 steps) with the identified ``controller.yaml`` against the same rule given
    the true values: steady RMS errors, their ratio, contact losses, settling times and
    overshoots of each; and for reference the
    shipped controller (data-sheet valve, the paper's ``B_x``) with the true ``T^_d``.
    """
    from hydro_force_control.sim.simulation import simulate
    from hydro_force_control.study.metrics import evaluate
    scenario = identification_scenario(plant, software, base)
    trace = simulate(scenario)
    moving = np.nonzero(trace.u_cmd != 0.0)[0]
    ident = identify(RunData.from_trace(trace, scenario))
    amplitudes = sorted({abs(p.u) for p in ident.pulses if p.used})
    td_true = true_deadtime(plant, software, amplitudes)
    k_true = plant.environment_stiffness
    flow = flow_errors(ident.actuator, plant)
    truth_ctrl, _ = tuned_controller(scenario.controller, td_true, k_true, plant.mass)
    # For reference: the shipped controller.yaml (the paper's values and data-sheet valve)
    # with the true deadtime as its estimate, what a user without identify would run.
    sheet_ctrl = replace(ControllerParams(), estimated_deadtime=td_true)
    runs = {}
    for name, ctrl, act in (('identified', ident.controller, ident.actuator),
                            ('true', truth_ctrl, true_actuator(plant)),
                            ('data sheet', sheet_ctrl, ActuatorParams())):
        s = closed_loop_scenario(plant, software, ctrl, act, name)
        runs[name] = evaluate(simulate(s), s)
    ident_m, true_m, sheet_m = runs['identified'], runs['true'], runs['data sheet']
    return {
        'flow_gain': plant.flow_gain, 'transport_delay': plant.transport_delay,
        'software_deadtime': software, 'stiffness': k_true,
        'friction': plant.coulomb_friction, 'air_fraction': plant.air_fraction,
        'deadtime_true': td_true, 'deadtime': ident.deadtime.value,
        'deadtime_error': ident.deadtime.value / td_true - 1.0,
        'stiffness_identified': ident.stiffness.value,
        'stiffness_error': ident.stiffness.value / k_true - 1.0,
        'flow_errors': flow, 'flow_error_max': max(abs(e) for e in flow.values()),
        'flow_gain_identified': ident.actuator.flow_gain,
        'mass': ident.mass.value, 'mass_sigma': ident.mass.sigma,
        'run_duration': float(trace.t[moving[-1]] - scenario.start_time) if len(moving)
        else 0.0,
        'run_relief': bool(np.any(trace.at_relief)),
        'run_end_stop': bool(np.any(trace.position <= 0.0)
                             or np.any(trace.position >= plant.stroke)),
        'run_max_contact_force': float(np.max(trace.contact_force)),
        'steady_rms': ident_m['steady_rms_max'], 'steady_rms_true': true_m['steady_rms_max'],
        'steady_ratio': ident_m['steady_rms_max'] / true_m['steady_rms_max'],
        'contact_losses': ident_m['contact_losses'],
        'contact_losses_true': true_m['contact_losses'],
        'settling_time': ident_m['settling_time_max'],
        'settling_time_true': true_m['settling_time_max'],
        'overshoot': ident_m['overshoot_max_pct'], 'overshoot_true': true_m['overshoot_max_pct'],
        'steady_rms_sheet': sheet_m['steady_rms_max'],
        'contact_losses_sheet': sheet_m['contact_losses'],
        'overshoot_sheet': sheet_m['overshoot_max_pct'],
        'proxy_viscosity': ident.controller.proxy_viscosity,
        'proxy_viscosity_true': truth_ctrl.proxy_viscosity,
    }


# --------------------------------------------------------------------------- the goals
#: The issue's goals: relative errors of T_d, K_r and the steady flow at |u| <= 0.1, and the
#: closed loop's steady-error ratio (identified / true values).
GOALS = {'deadtime_error': 0.10, 'stiffness_error': 0.15, 'flow_error_max': 0.15,
         'steady_ratio': 1.2}


def _evaluate_seeded(job):
    seed, index = job
    rng = np.random.default_rng(seed)
    for _ in range(index + 1):
        plant, software = random_plant(rng)
    return evaluate_plant(plant, software)


def evaluate_random_plants(count=20, seed=0, jobs=1):
    """Return :func:`evaluate_plant` of ``count`` plants from :func:`random_plant` (``seed``)."""
    work = [(seed, i) for i in range(count)]
    if jobs > 1:
        import multiprocessing
        with multiprocessing.get_context('spawn').Pool(jobs) as pool:
            return pool.map(_evaluate_seeded, work)
    return [_evaluate_seeded(w) for w in work]


# --------------------------------------------------------------------------- results as data
#: The data-sheet controller's overshoots the summary counts (%): the ones above this.
SHEET_OVERSHOOT_PCT = 100.0
#: A steady-error ratio within this of 1 is "the same steady error" (it shows as 1.00).
SAME_RATIO = 0.005
#: The per-plant columns of the table (``summary()['plants_table']``): name, unit, what.
#: Relative errors and fractions are in %, the rest in SI units.
TABLE_COLUMNS = (
    ('flow_gain', '', 'flow gain g of the plant valve'),
    ('transport_delay', 's', 'transport delay of the plant valve'),
    ('software_deadtime', 's', 'software deadtime of the relay'),
    ('stiffness', 'N/m', 'the true contact stiffness K_r'),
    ('friction', 'N', 'Coulomb friction F_c'),
    ('air_pct', '%', 'entrained air'),
    ('deadtime_true', 's', 'the true total deadtime T_d'),
    ('deadtime_error_pct', '%', 'identified / true T_d - 1'),
    ('stiffness_error_pct', '%', 'identified / true K_r - 1'),
    ('flow_error_max_pct', '%', 'largest |identified / true steady speed - 1| at FLOW_CHECK'),
    ('steady_rms', 'N', 'steady RMS error, identified controller.yaml'),
    ('steady_rms_true', 'N', 'steady RMS error, the rule given the true values'),
    ('steady_ratio', '', 'steady_rms / steady_rms_true'),
    ('contact_losses', '', 'contact losses, identified controller.yaml'),
    ('contact_losses_true', '', 'contact losses, the rule given the true values'),
    ('settling_time', 's', 'largest settling time, identified (null: a plateau never settles)'),
    ('settling_time_true', 's', 'largest settling time, true values (null: never settles)'),
    ('steady_rms_sheet', 'N', 'steady RMS error, shipped data-sheet controller'),
    ('contact_losses_sheet', '', 'contact losses, shipped data-sheet controller'),
    ('overshoot_sheet_pct', '%', 'largest overshoot, shipped data-sheet controller'),
    ('run_duration', 's', 'identification run, to its last command'),
)


#: The columns that are counts (the metrics give them as floats).
COUNTS = ('contact_losses', 'contact_losses_true', 'contact_losses_sheet')


def doc_run(jobs=2, plants=20, seed=0):
    """Return the goals over ``plants`` random plants of ``seed`` (what the docs quote)."""
    return {'seed': seed, 'results': evaluate_random_plants(plants, seed, jobs=jobs)}


def _row(r):
    """Return the table row of one :func:`evaluate_plant` result (:data:`TABLE_COLUMNS`)."""
    # Fractions become %; the overshoot metric is in % already.
    percent = {'air_pct': 'air_fraction', 'deadtime_error_pct': 'deadtime_error',
               'stiffness_error_pct': 'stiffness_error', 'flow_error_max_pct': 'flow_error_max'}
    source = dict(percent, overshoot_sheet_pct='overshoot_sheet')
    row = {name: (100.0 if name in percent else 1.0) * r[source.get(name, name)]
           for name, _, _ in TABLE_COLUMNS}
    for name in COUNTS:
        row[name] = int(r[name])
    return row


def summary(run):
    """
    Return the named results of :func:`doc_run` (``{key: Value}``).

    ``run``: ``{'seed': seed, 'results': [evaluate_plant(...) of each plant]}``. The worst
    plant is the one of the largest steady-error ratio, the best the smallest.
    """
    res = run['results']
    n = len(res)
    if n == 0:
        raise ValueError('identify: no plant evaluated (plants must be >= 1)')

    def worst(key):
        return max(abs(r[key]) for r in res)

    def within(key):
        return sum(abs(r[key]) <= GOALS[key] for r in res)

    ratios = [r['steady_ratio'] for r in res]
    w = max(range(n), key=lambda i: ratios[i])
    b = min(range(n), key=lambda i: ratios[i])
    over = [r['overshoot_sheet'] for r in res if r['overshoot_sheet'] > SHEET_OVERSHOOT_PCT]
    losing = [i for i, r in enumerate(res) if r['contact_losses_sheet'] > 0]
    kept = [r['steady_rms_sheet'] for r in res if r['contact_losses_sheet'] == 0]
    same = [i for i, x in enumerate(ratios) if abs(x - 1.0) < SAME_RATIO]
    rw, rb = res[w], res[b]
    small_retract = max(u for u in FLOW_CHECK if u < 0.0)
    out = {
        'plants': Value(n, '', 'random plants evaluated'),
        'seed': Value(run['seed'], '', 'seed of the random plants'),
        'goal_deadtime_error_pct': Value(100 * GOALS['deadtime_error'], '%',
                                         'goal on |T_d error|'),
        'goal_stiffness_error_pct': Value(100 * GOALS['stiffness_error'], '%',
                                          'goal on |K_r error|'),
        'goal_flow_error_pct': Value(100 * GOALS['flow_error_max'], '%',
                                     'goal on the steady flow error at |u| <= 0.1'),
        'goal_steady_ratio': Value(GOALS['steady_ratio'], '',
                                   'goal on the steady-error ratio identified / true'),
        'deadtime_error_max_pct': Value(100 * worst('deadtime_error'), '%', 'largest |T_d error|'),
        'stiffness_error_max_pct': Value(100 * worst('stiffness_error'), '%',
                                         'largest |K_r error|'),
        'flow_error_max_pct': Value(100 * worst('flow_error_max'), '%',
                                    'largest steady flow error at |u| <= 0.1'),
        'deadtime_within_goal': Value(within('deadtime_error'), '', 'plants within the T_d goal'),
        'stiffness_within_goal': Value(within('stiffness_error'), '',
                                       'plants within the K_r goal'),
        'flow_within_goal': Value(within('flow_error_max'), '', 'plants within the flow goal'),
        'steady_ratio_within_goal': Value(within('steady_ratio'), '',
                                          'plants within the steady-error ratio goal'),
        'steady_ratio_max': Value(max(ratios), '', 'largest steady-error ratio'),
        'same_steady_error_plants': Value(len(same), '',
                                          'plants whose ratio is 1 within 0.005'),
        'same_steady_error_rms_max': Value(max((res[i]['steady_rms'] for i in same),
                                               default=None), 'N',
                                           'largest steady RMS error of those plants'),
        'contact_losses': Value(sum(int(r['contact_losses']) for r in res), '',
                                'contact losses of the identified controllers, all plants'),
        'contact_losses_true': Value(sum(int(r['contact_losses_true']) for r in res), '',
                                     'contact losses given the true values, all plants'),
        'run_duration_range': Value([min(r['run_duration'] for r in res),
                                     max(r['run_duration'] for r in res)], 's',
                                    'shortest and longest identification run'),
        'run_contact_force_max': Value(max(r['run_max_contact_force'] for r in res), 'N',
                                       'largest contact force of the identification runs'),
        'run_relief_plants': Value(sum(r['run_relief'] for r in res), '',
                                   'plants whose identification run reached a relief'),
        'run_end_stop_plants': Value(sum(r['run_end_stop'] for r in res), '',
                                     'plants whose identification run reached an end stop'),
        'worst_plant': Value(w, '', 'the plant of the largest steady-error ratio'),
        'worst_steady_rms': Value(rw['steady_rms'], 'N', 'its steady RMS error, identified'),
        'worst_steady_rms_true': Value(rw['steady_rms_true'], 'N',
                                       'its steady RMS error, true values'),
        'worst_flow_gain': Value(rw['flow_gain'], '', 'its flow gain g'),
        'worst_stiffness': Value(rw['stiffness'], 'N/m', 'its contact stiffness'),
        'worst_deadtime_true': Value(rw['deadtime_true'], 's', 'its true T_d'),
        'worst_friction': Value(rw['friction'], 'N', 'its Coulomb friction'),
        'worst_air_pct': Value(100 * rw['air_fraction'], '%', 'its entrained air'),
        'worst_proxy_viscosity': Value(rw['proxy_viscosity'], 'N s/m',
                                       'B_x of its identified controller'),
        'worst_retract_opening': Value(small_retract, '',
                                       'the smallest retracting opening of FLOW_CHECK'),
        'worst_retract_flow_low_pct': Value(-100 * rw['flow_errors'][small_retract], '%',
                                            'how far its identified flow is below the '
                                            "plant's there (negative: above)"),
        'worst_flow_errors_pct': Value([100 * rw['flow_errors'][u] for u in FLOW_CHECK], '%',
                                       'its flow errors at flow_check_openings'),
        'flow_check_openings': Value(list(FLOW_CHECK), '',
                                     'the openings u of the flow errors'),
        'best_plant': Value(b, '', 'the plant of the smallest steady-error ratio'),
        'best_steady_ratio': Value(ratios[b], '', 'its steady-error ratio'),
        'best_deadtime_error_pct': Value(100 * rb['deadtime_error'], '%', 'its T_d error'),
        'sheet_overshoot_threshold_pct': Value(SHEET_OVERSHOOT_PCT, '%',
                                               'overshoots counted above this'),
        'sheet_overshoot_plants': Value(len(over), '',
                                        'plants the data-sheet controller overshoots above it'),
        'sheet_overshoot_range_pct': Value([min(over), max(over)] if over else None, '%',
                                           'smallest and largest of those overshoots'),
        'sheet_contact_loss_plants': Value(len(losing), '',
                                           'plants where the data-sheet controller loses contact'),
        'sheet_contact_loss_plant_ids': Value(losing, '', 'those plants'),
        'sheet_contact_losses': Value([int(res[i]['contact_losses_sheet']) for i in losing], '',
                                      'their contact losses'),
        'sheet_steady_rms_range': Value([min(kept), max(kept)] if kept else None, 'N',
                                        'data-sheet steady RMS error on the other plants'),
        'plants_table': Value([_row(r) for r in res], '',
                              'one row per plant: ' + '; '.join(
                                  f'{c} ({u or "1"}) {what}' for c, u, what in TABLE_COLUMNS)),
    }
    return out


def _f(value, fmt, none='not settled'):
    return none if value is None else format(value, fmt)


def goal_block(values):
    """Return the goals block of docs/identify.md: the summary line and the table (from JSON)."""
    v = values
    n = v['plants']
    lo, hi = v['run_duration_range']
    line = (
        f'`--plants {n} --seed {v["seed"]}`: {n} plants: T_d error max '
        f'{v["deadtime_error_max_pct"]:.1f} % ({v["deadtime_within_goal"]}/{n} within '
        f'{v["goal_deadtime_error_pct"]:.0f} %), K_r error max '
        f'{v["stiffness_error_max_pct"]:.1f} % ({v["stiffness_within_goal"]}/{n} within '
        f'{v["goal_stiffness_error_pct"]:.0f} %), flow error max '
        f'{v["flow_error_max_pct"]:.1f} % ({v["flow_within_goal"]}/{n} within '
        f'{v["goal_flow_error_pct"]:.0f} %); closed loop: steady-error ratio max '
        f'{v["steady_ratio_max"]:.2f} ({v["steady_ratio_within_goal"]}/{n} at most '
        f'{v["goal_steady_ratio"]:g}), contact losses {v["contact_losses"]} (true values: '
        f'{v["contact_losses_true"]}); identification run {lo:.1f}-{hi:.1f} s, largest contact '
        f'force {v["run_contact_force_max"]:.0f} N, relief reached in {v["run_relief_plants"]}, '
        f'an end stop in {v["run_end_stop_plants"]}.')
    rows = []
    for i, r in enumerate(v['plants_table']):
        rows.append((
            i, f'{r["flow_gain"]:.2f}', f'{1e3 * r["transport_delay"]:.0f}',
            f'{r["software_deadtime"]:.2f}', f'{r["stiffness"]:.3g}', f'{r["friction"]:.0f}',
            f'{r["air_pct"]:.1f}', f'{r["deadtime_true"]:.3f}',
            f'{r["deadtime_error_pct"]:+.1f}', f'{r["stiffness_error_pct"]:+.1f}',
            f'{r["flow_error_max_pct"]:.1f}',
            f'{r["steady_rms"]:.1f} / {r["steady_rms_true"]:.1f}', f'{r["steady_ratio"]:.2f}',
            f'{r["contact_losses"]} / {r["contact_losses_true"]}',
            f'{_f(r["settling_time"], ".1f")} / {_f(r["settling_time_true"], ".1f")}',
            f'{r["steady_rms_sheet"]:.0f}, {r["contact_losses_sheet"]}, '
            f'{r["overshoot_sheet_pct"]:.0f}', f'{r["run_duration"]:.1f}'))
    table = markdown_table(
        ('plant', 'g', 'transport (ms)', 'software (s)', 'K_r (N/m)', 'F_c (N)', 'air (%)',
         'true T_d (s)', 'T_d error (%)', 'K_r error (%)', 'flow error max (%)',
         'steady RMS identified / true (N)', 'ratio', 'contact losses', 'settling (s)',
         'data sheet: RMS (N), losses, overshoot (%)', 'run (s)'), rows)
    return f'{line}\n\n{table}'


#: The blocks of docs/identify.md rendered from this study's results (``tools.docs``).
DOC_BLOCKS = {'identify-goals': ('identify', goal_block)}
