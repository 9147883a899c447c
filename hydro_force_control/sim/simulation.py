"""
Offline closed loop: controller, deadtime and plant in one loop, with no DDS in between.

``simulate(scenario)`` runs exactly the pieces the ROS nodes wrap (``ForceController``,
``DelayLine``, ``HydraulicPlant``) with the same sensor arithmetic (``sensing``), so a behaviour
seen in a ROS run can be reproduced offline and the other way round. Each controller sample k:

1. the plant is measured at ``t_k = k T`` (gauge pressures, quantised encoder position);
2. ``f = A_h p_h - A_r p_r`` and ``v`` by backward difference of the encoder;
3. from ``start_time`` on, ``u_cmd = controller.step(f, f_d(t_k), v)`` (the controller is reset
   at activation); before it, the valve is held closed (``u_cmd = 0``);
4. ``u_applied`` is ``u_cmd`` delayed by ``deadtime / T`` whole samples (the software deadtime);
5. the plant advances ``T`` with ``u_applied`` held (zero-order hold).

The run is deterministic: the same scenario gives the same trace bit for bit.
"""

from dataclasses import dataclass, field, fields, replace
import math
from pathlib import Path
import re
from typing import Optional, Tuple

from hydro_force_control.algorithms import make_controller
from hydro_force_control.controller import ControllerParams
from hydro_force_control.deadtime import delay_samples, DelayLine
from hydro_force_control.hydraulics import ActuatorParams, QuasiStaticModel
from hydro_force_control.sim.plant import HydraulicPlant, PlantParams
from hydro_force_control.sensing import (
    force_from_pressures, through_fluid_pressure, VelocityEstimator)
import numpy as np
import yaml


@dataclass(frozen=True)
class TargetProfile:
    """
    Target force ``f_d(t)`` (N) as a function of time (s); build with ``steps`` or ``chirp``.

    ``profile(t)`` returns the target at time ``t``.
    """

    kind: str
    levels: Tuple[float, ...] = ()
    times: Tuple[float, ...] = ()
    offset: float = 0.0
    amplitude: float = 0.0
    first_period: float = 0.0
    last_period: float = 0.0
    period_step: float = 0.0
    start: float = 0.0
    cycle_starts: Tuple[float, ...] = field(default=(), repr=False)
    cycle_periods: Tuple[float, ...] = field(default=(), repr=False)

    @classmethod
    def steps(cls, levels, times):
        """
        Piecewise-constant target: ``levels[i]`` (N) from ``times[i]`` (s) on.

        Before ``times[0]`` the target is 0 N. ``times`` must be strictly increasing.
        """
        levels = tuple(float(x) for x in levels)
        times = tuple(float(x) for x in times)
        if not levels or len(levels) != len(times):
            raise ValueError(
                f'steps need as many levels as times (>= 1), got {len(levels)} and {len(times)}')
        for name, seq in (('levels', levels), ('times', times)):
            if not all(math.isfinite(x) for x in seq):
                raise ValueError(f'steps {name} must be finite, got {seq!r}')
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError(f'steps times must be strictly increasing, got {times!r}')
        return cls(kind='steps', levels=levels, times=times)

    @classmethod
    def chirp(cls, offset, amplitude, first_period, last_period, period_step, start):
        """
        Chirp of paper Sec. 5.7: ``offset + amplitude sin(.)``, one period per cycle.

        Cycle i lasts ``first_period - i period_step`` seconds, down to ``last_period``
        (8.0 s to 2.5 s by 0.1 s in the paper: 56 cycles, 294 s). The phase is continuous;
        before ``start`` and after the last cycle the target is ``offset`` (N).
        """
        values = {'offset': offset, 'amplitude': amplitude, 'first_period': first_period,
                  'last_period': last_period, 'period_step': period_step, 'start': start}
        for name, value in values.items():
            if not math.isfinite(value):
                raise ValueError(f'chirp {name} must be finite, got {value!r}')
        if not (first_period > 0.0 and last_period > 0.0 and period_step > 0.0):
            raise ValueError('chirp periods and period_step must be > 0 s, got '
                             f'{first_period!r}, {last_period!r}, {period_step!r}')
        n = int(round((first_period - last_period) / period_step)) + 1
        if n < 1 or abs(first_period - (n - 1) * period_step - last_period) > 1e-9:
            raise ValueError('chirp (first_period - last_period) must be a non-negative whole '
                             f'multiple of period_step, got {first_period!r}, {last_period!r}, '
                             f'{period_step!r}')
        periods = tuple(first_period - i * period_step for i in range(n))
        starts = tuple(start + sum(periods[:i]) for i in range(n))
        return cls(kind='chirp', offset=float(offset), amplitude=float(amplitude),
                   first_period=float(first_period), last_period=float(last_period),
                   period_step=float(period_step), start=float(start), cycle_starts=starts,
                   cycle_periods=periods)

    @classmethod
    def from_dict(cls, spec):
        """Build from a YAML mapping ``{steps: {levels, times}}`` or ``{chirp: {...}}``."""
        if not isinstance(spec, dict) or len(spec) != 1:
            raise ValueError(f"target must be a mapping with one key 'steps' or 'chirp', "
                             f'got {spec!r}')
        (kind, args), = spec.items()
        if kind not in ('steps', 'chirp') or not isinstance(args, dict):
            raise ValueError(f"target must be 'steps' or 'chirp' with a mapping, got {spec!r}")
        try:
            return getattr(cls, kind)(**args)
        except TypeError as exc:
            raise ValueError(f'target {kind}: {exc}') from None

    @property
    def end(self):
        """Return the time (s) after which the profile stays constant."""
        if self.kind == 'steps':
            return self.times[-1]
        return self.cycle_starts[-1] + self.cycle_periods[-1]

    def __call__(self, t):
        """Return ``f_d(t)`` in N."""
        if self.kind == 'steps':
            level = 0.0
            for t_i, level_i in zip(self.times, self.levels):
                if t >= t_i:
                    level = level_i
                else:
                    break
            return level
        if t < self.start or t >= self.end:
            return self.offset
        i = self.cycle_index(t)
        phase = (t - self.cycle_starts[i]) / self.cycle_periods[i]
        return self.offset + self.amplitude * math.sin(2.0 * math.pi * phase)

    def cycle_index(self, t):
        """Return the chirp cycle that contains ``t`` (bisection over the cycle starts)."""
        starts = self.cycle_starts
        lo, hi = 0, len(starts) - 1
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if starts[mid] <= t:
                lo = mid
            else:
                hi = mid - 1
        return lo


@dataclass(frozen=True)
class Scenario:
    """
    One closed-loop run: controller, plant, software deadtime, target and timing (SI units).

    ``actuator`` is the controller's model of the circuit (Theta_s and the force from the
    pressures); it defaults to Table 1 and may differ from ``plant.actuator`` on purpose.
    ``command``, if set, replaces the controller by an open-loop valve command profile
    ``u(t)`` (clipped to [-1, 1]), as in the paper's deadtime experiment (Sec. 5.2, E0).
    ``algorithm`` names the controller (``algorithms.ALGORITHMS``: 'paper' is eq. 13/36) and
    ``algorithm_options`` its own tuning values as (name, value) pairs.
    """

    controller: ControllerParams = field(default_factory=ControllerParams)
    plant: PlantParams = field(default_factory=lambda: PlantParams.preset('paper_lab'))
    deadtime: float = 0.0
    target: TargetProfile = field(
        default_factory=lambda: TargetProfile.steps([0.0, 200.0, 700.0, 200.0, 700.0],
                                                    [0.0, 2.0, 7.0, 12.0, 17.0]))
    start_time: float = 2.0
    duration: float = 22.0
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    name: str = 'scenario'
    command: Optional[TargetProfile] = None
    algorithm: str = 'paper'
    algorithm_options: Tuple[Tuple[str, float], ...] = ()

    def __post_init__(self):
        for name in ('deadtime', 'start_time', 'duration'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be a finite number >= 0 s, got {value!r}')
        if self.duration <= 0.0:
            raise ValueError(f'duration must be > 0 s, got {self.duration!r}')
        delay_samples(self.deadtime, self.controller.period)
        make_controller(self.algorithm, self.controller, QuasiStaticModel(self.actuator),
                        dict(self.algorithm_options))

    @property
    def steps(self):
        """Return the number of controller samples in the run."""
        return int(round(self.duration / self.controller.period))

    @classmethod
    def from_dict(cls, spec, base=None):
        """
        Build a scenario from a mapping (the YAML layout), on top of ``base`` (or defaults).

        Keys: ``name``, ``deadtime``, ``start_time``, ``duration``, ``controller`` (fields of
        ``ControllerParams``), ``plant`` (``preset``, ``environment`` and fields of
        ``PlantParams``, with ``actuator`` for its circuit), ``actuator`` (the controller's
        model), ``target`` (``steps`` or ``chirp``), ``command`` (an open-loop valve profile
        in the same form, instead of the controller) and ``algorithm`` (a name, or a mapping
        with ``name`` and the algorithm's options). Unknown keys are errors.
        """
        if not isinstance(spec, dict):
            raise ValueError(f'a scenario must be a mapping, got {type(spec).__name__}')
        base = base if base is not None else cls()
        known = {f.name for f in fields(cls)} - {'algorithm_options'}  # via 'algorithm'
        unknown = sorted(set(spec) - known)
        if unknown:
            raise ValueError(f'unknown scenario keys {unknown}; known: {sorted(known)}')
        changes = {}
        for key in ('name', 'deadtime', 'start_time', 'duration'):
            if key in spec:
                changes[key] = spec[key]
        if 'controller' in spec:
            changes['controller'] = _replace_fields(base.controller, spec['controller'],
                                                    'controller')
        if 'actuator' in spec:
            changes['actuator'] = _replace_fields(base.actuator, spec['actuator'], 'actuator')
        if 'plant' in spec:
            changes['plant'] = _plant_from_dict(base.plant, spec['plant'])
        if 'target' in spec:
            changes['target'] = TargetProfile.from_dict(spec['target'])
        if 'algorithm' in spec:
            algo = spec['algorithm']
            if isinstance(algo, str):
                algo = {'name': algo}
            if not isinstance(algo, dict) or 'name' not in algo:
                raise ValueError(
                    f'algorithm must be a name or a mapping with a name, got {algo!r}')
            algo = dict(algo)
            changes['algorithm'] = str(algo.pop('name'))
            changes['algorithm_options'] = tuple(sorted(algo.items()))
        if 'command' in spec:
            changes['command'] = (None if spec['command'] is None
                                  else TargetProfile.from_dict(spec['command']))
        try:
            return replace(base, **changes)
        except TypeError as exc:
            raise ValueError(f'scenario: {exc}') from None

    @classmethod
    def from_yaml(cls, path):
        """Load a scenario file (the ``scenario:`` block of an experiment file, or the file)."""
        spec = load_yaml(path)
        return cls.from_dict(spec.get('scenario', spec) if isinstance(spec, dict) else spec)


class _Loader(yaml.SafeLoader):
    """SafeLoader that reads ``1.0e4`` and ``5e5`` as floats (YAML 1.2), as ROS does."""


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                |[-+]?\.(?:inf|Inf|INF)
                |\.(?:nan|NaN|NAN))$""", re.X),
    list('-+0123456789.'))


def load_yaml(path):
    """Read a YAML mapping, with one-line ``ValueError`` messages for missing or bad files."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f'cannot read {path}: {exc.strerror}') from None
    try:
        data = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        raise ValueError(f'{path}: malformed YAML{where}') from None
    if not isinstance(data, dict):
        raise ValueError(f'{path}: expected a mapping at the top level')
    return data


def _replace_fields(obj, changes, what):
    if not isinstance(changes, dict):
        raise ValueError(f'{what} must be a mapping, got {changes!r}')
    known = {f.name: f for f in fields(obj)}
    unknown = sorted(set(changes) - set(known))
    if unknown:
        raise ValueError(f'unknown {what} parameters {unknown}')
    clean = {}
    for key, value in changes.items():
        default = getattr(obj, key)
        # YAML writes 5 for 5.0; accept ints for float fields but never bools for numbers.
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        clean[key] = value
    try:
        return replace(obj, **clean)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{what}: {exc}') from None


def _plant_from_dict(base, spec):
    if not isinstance(spec, dict):
        raise ValueError(f'plant must be a mapping, got {spec!r}')
    spec = dict(spec)
    preset = spec.pop('preset', None)
    environment = spec.pop('environment', None)
    actuator = spec.pop('actuator', None)
    if preset is not None or environment is not None:
        try:
            plant = PlantParams.preset(preset or 'paper_lab',
                                       environment=environment or 'rubber')
        except (TypeError, ValueError, KeyError) as exc:
            raise ValueError(f'plant: {exc}') from None
    else:
        plant = base
    if actuator is not None:
        spec['actuator'] = _replace_fields(plant.actuator, actuator, 'plant actuator')
    return _replace_fields(plant, spec, 'plant')


# Per-sample records of a run, in the order the columns appear in CSV files.
TRACE_FIELDS = ('t', 'f_d', 'f', 'v_est', 'u_cmd', 'u_applied', 'v_x_raw', 'v_x', 'V_RE', 'V_D',
                'limited', 'p_h', 'p_r', 'position', 'velocity', 'hydraulic_force',
                'contact_force', 'in_contact', 'at_relief', 'active')


@dataclass(frozen=True)
class Trace:
    """
    Numpy arrays per controller sample (SI units), one attribute per name in TRACE_FIELDS.

    ``f``, ``p_h``, ``p_r``, ``position`` and ``v_est`` are what the controller saw (sensors);
    ``velocity``, ``hydraulic_force``, ``contact_force``, ``in_contact`` and ``at_relief`` are the
    plant's ground truth. ``active`` is True once the controller runs; ``limited`` is the
    stabilizer's projection (-1/0/+1).
    """

    t: np.ndarray
    f_d: np.ndarray
    f: np.ndarray
    v_est: np.ndarray
    u_cmd: np.ndarray
    u_applied: np.ndarray
    v_x_raw: np.ndarray
    v_x: np.ndarray
    V_RE: np.ndarray
    V_D: np.ndarray
    limited: np.ndarray
    p_h: np.ndarray
    p_r: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    hydraulic_force: np.ndarray
    contact_force: np.ndarray
    in_contact: np.ndarray
    at_relief: np.ndarray
    active: np.ndarray

    def __len__(self):
        """Return the number of samples."""
        return len(self.t)

    def to_csv(self, path):
        """Write the trace as CSV with a header row (booleans as 0/1)."""
        columns = np.column_stack([getattr(self, name).astype(float) for name in TRACE_FIELDS])
        np.savetxt(path, columns, delimiter=',', header=','.join(TRACE_FIELDS), comments='',
                   fmt='%.17g')

    @classmethod
    def from_csv(cls, path):
        """Read a trace written by :meth:`to_csv`."""
        data = np.genfromtxt(path, delimiter=',', names=True)
        arrays = {}
        for name in TRACE_FIELDS:
            column = np.asarray(data[name], dtype=float)
            if name in ('in_contact', 'at_relief', 'active'):
                column = column.astype(bool)
            elif name == 'limited':
                column = column.astype(np.int8)
            arrays[name] = column
        return cls(**arrays)


def simulate(scenario, progress=None):
    """
    Run ``scenario`` and return its :class:`Trace`.

    ``progress``, if given, is called as ``progress(k, n)`` every 500 samples.
    """
    ctrl_params = scenario.controller
    T = ctrl_params.period
    n = scenario.steps
    plant = HydraulicPlant(scenario.plant)
    controller = make_controller(scenario.algorithm, ctrl_params,
                                 QuasiStaticModel(scenario.actuator),
                                 dict(scenario.algorithm_options))
    delay = DelayLine(delay_samples(scenario.deadtime, T))
    velocity_estimator = VelocityEstimator(T)
    target = scenario.target
    command = scenario.command
    actuator = scenario.actuator
    start_k = int(math.ceil(scenario.start_time / T - 1e-9))
    rows = np.zeros((n, len(TRACE_FIELDS)))
    for k in range(n):
        t = k * T
        meas = plant.measure()
        # The pressures take the same absolute-Pa round trip as over FluidPressure, so a
        # lockstep ROS run of the controller node computes the very same f, bit for bit.
        f = force_from_pressures(through_fluid_pressure(meas.head_pressure),
                                 through_fluid_pressure(meas.rod_pressure), actuator)
        v = velocity_estimator.update(meas.position, t)
        f_d = target(t)
        if command is not None:
            u_cmd = min(max(command(t), -1.0), 1.0)
            v_x_raw = v_x = V_RE = V_D = 0.0
            limited = 0
        elif k >= start_k:
            if k == start_k:
                controller.reset()
            if getattr(controller, 'uses_position', False):
                u_cmd = controller.step(f, f_d, v, meas.position)
            else:
                u_cmd = controller.step(f, f_d, v)
            s = controller.state
            v_x_raw, v_x, V_RE, V_D, limited = s.v_x_raw, s.v_x, s.V_RE, s.V_D, s.limited
        else:
            u_cmd = 0.0
            v_x_raw = v_x = V_RE = V_D = 0.0
            limited = 0
        u_applied = delay.push(u_cmd)
        truth = plant.truth()
        rows[k] = (t, f_d, f, v, u_cmd, u_applied, v_x_raw, v_x, V_RE, V_D, limited,
                   meas.head_pressure, meas.rod_pressure, meas.position, truth.velocity,
                   truth.hydraulic_force, truth.contact_force, truth.in_contact,
                   truth.at_relief, k >= start_k)
        plant.advance(u_applied, T)
        if progress is not None and (k + 1) % 500 == 0:
            progress(k + 1, n)
    arrays = {name: rows[:, i] for i, name in enumerate(TRACE_FIELDS)}
    for name in ('in_contact', 'at_relief', 'active'):
        arrays[name] = arrays[name].astype(bool)
    arrays['limited'] = arrays['limited'].astype(np.int8)
    return Trace(**arrays)
