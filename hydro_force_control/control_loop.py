"""
One cycle of the force controller, for the controller node, ``simulate()`` and bag replay.

:class:`ControlLoop` owns everything between the sensor messages and the valve command: the
conversion of absolute pressures to the force ``f = A_h p_h - A_r p_r``, the plausibility check
of every sample (:class:`LoopSettings`), the encoder velocity estimate, the target range (a
target outside it is refused, the last valid one kept), the fail-closed supervisor (stale or
absent data, disarmed, before ``start_time``, no target yet -> ``u = 0``), the
lockstep stamp matching, the algorithm's ``step`` (paper eq. 13/36 or a baseline, by name from
:mod:`hydro_force_control.algorithms`) and the state record of the cycle (:data:`STATE_FIELDS`).

The ROS node converts messages and calls these methods; ``simulate()`` calls the same methods
with the plant's measurements; bag replay calls them with the recorded messages. A behaviour
seen in one is therefore the behaviour of the others, bit for bit in lockstep. No ROS import.
"""

from dataclasses import dataclass, fields, replace
import math
from typing import NamedTuple

from hydro_force_control.algorithms import ALGORITHMS, make_controller
from hydro_force_control.controller import BRANCH_CODES, ControllerParams, INITIAL_STATE
from hydro_force_control.estimation import Estimation
from hydro_force_control.hydraulics import ActuatorParams, QuasiStaticModel
from hydro_force_control.sensing import (absolute_to_gauge, ATMOSPHERIC_PRESSURE,
                                         force_from_pressures, VelocityEstimator)
from hydro_force_control.spec import check_field_ranges, INF, param
from hydro_force_control.supervisor import SENSOR_STREAMS, Supervisor

#: Layout of one cycle's record: the controller node's ``~/state`` topic
#: (std_msgs/Float64MultiArray, this order), bag replay's columns and the offline trace.
#: ``branch``: :data:`~hydro_force_control.controller.BRANCH_CODES`; ``active``/``armed``: 0/1;
#: ``position``: the encoder position (m) the cycle used; ``f_d``: NaN while no valid target
#: has arrived (the valve is then closed).
#: ``stiffness_estimate`` (N/m) and ``deadtime_estimate`` (s): the ``K^_r`` and ``T^_d`` the
#: cycle used (the configured values unless estimated online; NaN for an algorithm without).
#: New fields go at the end: bag replay reads old bags, which lack them, as NaN.
STATE_FIELDS = ('t', 'f_d', 'f', 'u', 'v', 'v_x_raw', 'v_x', 'V_RE', 'V_D', 'branch',
                'bound_min', 'bound_max', 'limited', 'active', 'armed', 'position',
                'stiffness_estimate', 'deadtime_estimate')

#: Name of the cylinder's joint in ``sensor_msgs/JointState`` (the plant publishes it).
JOINT_NAME = 'cylinder'

PRESSURE_STREAMS = SENSOR_STREAMS[:2]

#: Why the valve stays closed before the first valid target: a (re)started controller must not
#: drive towards an implicit 0 N, which would unload a contact the last controller held.
WAITING_FOR_TARGET = 'waiting for target_force (no valid target received since start)'


@dataclass(frozen=True)
class LoopSettings:
    """
    How the control loop treats its inputs (SI units; the controller node's parameters).

    The plausibility bounds reject a sample before it reaches the controller: absolute chamber
    pressure within ``[pressure_min, pressure_max]``, encoder position within
    ``[position_min, position_max]``, and no larger change from the last accepted sample than
    ``max_pressure_change`` / ``max_position_change`` (while that sample is fresh). A rejected
    sample changes nothing; its stream goes stale after ``sensor_timeout`` and the valve closes.
    """

    sensor_timeout: float = param(
        0.1, 'Pressure/encoder data older than this (or absent, or rejected as implausible) '
        '-> u = 0 and ERROR on /diagnostics', 's', 0.0, 10.0)
    start_armed: bool = param(True, 'Armed at startup (else wait for ~/enable true)',
                              read_only=True)
    lockstep: bool = param(False, 'Lockstep: step once per complete sensor set stamped by the '
                           'plant (deterministic replay with use_sim_time) instead of on the '
                           'timer', read_only=True)
    algorithm: str = param('paper', 'Force-control algorithm: ' + ', '.join(ALGORITHMS)
                           + " ('paper' is eq. 13, or eq. 36 with stabilizer_enabled)",
                           read_only=True)
    joint_name: str = param(JOINT_NAME, 'Joint of joint_states that is the cylinder rod; '
                            'messages without it are dropped', read_only=True)
    pressure_min: float = param(
        2.0e4, 'Lowest plausible absolute chamber pressure (a broken wire reads ~0 Pa)', 'Pa')
    pressure_max: float = param(
        4.0e6, 'Highest plausible absolute chamber pressure (above every relief pressure)',
        'Pa')
    position_min: float = param(-0.01, 'Lowest plausible rod position (stroke start minus a '
                                'margin)', 'm', -INF)
    position_max: float = param(0.21, 'Highest plausible rod position (stroke end plus a '
                                'margin)', 'm', -INF)
    max_pressure_change: float = param(
        1.5e6, 'Largest plausible change of a chamber pressure from one sample to the next',
        'Pa')
    max_position_change: float = param(
        0.02, 'Largest plausible change of the rod position from one sample to the next', 'm')
    # The contact force f = A_h P_h - A_r P_r is unilateral: the environment only pushes back,
    # so a negative target (a pull) has no meaning for it and the lower bound is >= 0 N.
    target_force_min: float = param(
        0.0, 'Lowest accepted target force (>= 0: the environment only pushes back); a target '
        'outside [target_force_min, target_force_max] is refused with an ERROR and the last '
        'valid one kept', 'N', 0.0, 1.0e6, lo_open=False)
    target_force_max: float = param(
        1500.0, "Highest accepted target force; at most the model's force limit F_hM "
        '(force_limits(), the head relief)', 'N', 0.0, 1.0e6)

    def __post_init__(self):
        check_field_ranges(self)
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f'algorithm must be one of {", ".join(ALGORITHMS)}, '
                             f'got {self.algorithm!r}')
        if not self.joint_name:
            raise ValueError('joint_name must not be empty')
        if not self.pressure_min < self.pressure_max:
            raise ValueError(f'pressure_min ({self.pressure_min:g} Pa) must be < pressure_max '
                             f'({self.pressure_max:g} Pa)')
        if not self.position_min < self.position_max:
            raise ValueError(f'position_min ({self.position_min:g} m) must be < position_max '
                             f'({self.position_max:g} m)')
        if not self.target_force_min < self.target_force_max:
            raise ValueError(f'target_force_min ({self.target_force_min:g} N) must be < '
                             f'target_force_max ({self.target_force_max:g} N)')

    @property
    def target_range(self):
        """Return ``(target_force_min, target_force_max)`` in N."""
        return (self.target_force_min, self.target_force_max)

    def check_against(self, actuator):
        """
        Raise ``ValueError`` unless the settings fit ``actuator``.

        ``pressure_max`` must lie above its reliefs, and the target range inside the model's
        force limits (a target the reliefs cannot produce is never reached).
        """
        relief = max(actuator.P_hM, actuator.P_rM, actuator.P_M) + ATMOSPHERIC_PRESSURE
        if not self.pressure_max > relief:
            raise ValueError(f'pressure_max ({self.pressure_max:g} Pa absolute) must be above '
                             f'the highest relief pressure ({relief:g} Pa absolute)')
        lo, hi = QuasiStaticModel(actuator).force_limits()
        if not (lo <= self.target_force_min and self.target_force_max <= hi):
            raise ValueError(f'target range [{self.target_force_min:g}, '
                             f'{self.target_force_max:g}] N must lie inside the force limits '
                             f'[{lo:g}, {hi:g}] N of the actuator (force_limits())')


class Cycle(NamedTuple):
    """
    What one cycle computed: inputs, command, the algorithm's state, supervision (SI units).

    ``state`` is the algorithm's ``ControllerState`` (the idle state when inactive);
    ``reason`` why the valve is closed ('' when active); ``fault`` the error of a cycle that
    failed (the valve is then closed too); ``stiffness_estimate`` (N/m) and
    ``deadtime_estimate`` (s) the ``K^_r`` and ``T^_d`` the cycle used.
    """

    t: float
    f_d: float
    f: float
    u: float
    v: float
    position: float
    state: object
    active: bool
    armed: bool
    reason: str
    fault: str
    stale: tuple = ()
    stiffness_estimate: float = math.nan
    deadtime_estimate: float = math.nan

    def row(self):
        """Return the record in :data:`STATE_FIELDS` order (floats)."""
        s = self.state
        return (self.t, self.f_d, self.f, self.u, self.v, s.v_x_raw, s.v_x, s.V_RE, s.V_D,
                BRANCH_CODES.get(s.branch, 0.0), s.bound_min, s.bound_max, float(s.limited),
                1.0 if self.active else 0.0, 1.0 if self.armed else 0.0, self.position,
                self.stiffness_estimate, self.deadtime_estimate)


class ControlLoop:
    """
    The controller's input handling and one cycle per :meth:`cycle` (see the module doc).

    ``controller``: :class:`ControllerParams`; ``actuator``: the controller's model of the
    circuit (:class:`ActuatorParams`); ``settings``: :class:`LoopSettings`; ``options``: the
    algorithm's own tuning values (a mapping); ``start_time`` (s): the valve stays closed
    before it; ``profile``: a callable ``f_d(t)`` (N) that replaces the target input (its
    values pass the same target range check). Input methods return ``''`` when the sample was
    used, else a one-line reason (the caller may log it); counters in :attr:`counts`.
    ``f_d`` is None until a valid target arrives: until then the valve stays closed
    (:data:`WAITING_FOR_TARGET`); ``target_refusal`` says why the last target was refused
    ('' once a valid one is taken).
    """

    def __init__(self, controller=None, actuator=None, settings=None, options=None,
                 start_time=-math.inf, profile=None):
        self.settings = settings if settings is not None else LoopSettings()
        self.actuator = actuator if actuator is not None else ActuatorParams()
        self.settings.check_against(self.actuator)
        self.model = QuasiStaticModel(self.actuator)
        self.options = dict(options or {})
        params = controller if controller is not None else ControllerParams()
        check_extensions(self.settings.algorithm, params)
        self.algorithm = make_controller(self.settings.algorithm, params, self.model,
                                         self.options)
        self.controller_params = params
        self.estimation = Estimation(params) if params.estimates else None
        self._uses_position = bool(getattr(self.algorithm, 'uses_position', False))
        self.velocity = VelocityEstimator(params.period)
        self.supervisor = Supervisor(self.settings.sensor_timeout,
                                     armed=self.settings.start_armed, start_time=start_time)
        self.limits = self.model.force_limits()
        self.profile = profile
        self.pressures = {s: math.nan for s in PRESSURE_STREAMS}
        self.position = math.nan
        self.v = 0.0
        self.f_d = None
        self.target_refusal = ''
        self.counts = {'cycles': 0, 'dropped_messages': 0, 'refused_targets': 0,
                       'implausible_samples': 0, 'wrong_joint_messages': 0, 'faults': 0,
                       'saturated': 0, 'limited': 0}
        self.rejected = {}      # stream -> why its last sample was refused (until accepted)
        self._accepted = {}     # stream -> (value, receive time) of the last accepted sample
        self._stamps = {}
        self._last_step_ns = -1
        self._reset_pending = False
        self.last = None

    # ------------------------------------------------------------------ configuration
    @property
    def period(self):
        """Return the control period T (s)."""
        return self.controller_params.period

    def reconfigure(self, controller=None, actuator=None, sensor_timeout=None,
                    target_range=None):
        """
        Apply new parameters between cycles, without a jump in the command.

        The algorithm keeps its proxy when it supports ``set_params`` (the paper's controller);
        otherwise it is rebuilt and reset at the next active cycle. A held target outside a new
        ``target_range`` (N, N) is dropped: the valve closes until a target inside arrives.
        """
        if target_range is not None and tuple(target_range) != self.settings.target_range:
            lo, hi = target_range
            self.settings = replace(self.settings, target_force_min=lo, target_force_max=hi)
            if self.f_d is not None and not lo <= self.f_d <= hi:
                self.target_refusal = (f'held target {self.f_d:.6g} N outside the new target '
                                       f'range [{lo:.6g}, {hi:.6g}] N; dropped')
                self.f_d = None
        if actuator is not None and actuator != self.actuator:
            self.settings.check_against(actuator)
            self.actuator = actuator
            self.model = QuasiStaticModel(actuator)
            self.limits = self.model.force_limits()
            if hasattr(self.algorithm, 'model'):
                self.algorithm.model = self.model
        if controller is not None and controller != self.controller_params:
            check_extensions(self.settings.algorithm, controller)
            if _estimation_changed(self.controller_params, controller):
                self.estimation = _new_estimation(self.controller_params, controller,
                                                  self.algorithm)
            if hasattr(self.algorithm, 'set_params'):
                self.algorithm.set_params(controller)
            else:
                self.algorithm = make_controller(self.settings.algorithm, controller,
                                                 self.model, self.options)
                self._reset_pending = True
            self.controller_params = controller
            self.velocity.period = controller.period
        if sensor_timeout is not None:
            self.supervisor.set_timeout(sensor_timeout)
            self.settings = replace(self.settings, sensor_timeout=sensor_timeout)

    def arm(self, armed=True):
        """Arm or disarm; arming resets the proxy on the next active cycle."""
        self.supervisor.arm(armed)

    # ------------------------------------------------------------------ inputs
    def pressure(self, stream, p_absolute, now, stamp_ns=0):
        """
        Take a sample of ``stream``: absolute chamber pressure in Pa, received at ``now`` (s).

        ``stamp_ns`` is the message's header stamp (used in lockstep).
        """
        if not _is_number(p_absolute):
            self.counts['dropped_messages'] += 1
            return f'dropped non-finite {stream} {p_absolute!r}'
        s = self.settings
        why = self._implausible(stream, p_absolute, now, s.pressure_min, s.pressure_max,
                                s.max_pressure_change, 'Pa')
        if why:
            return why
        self.pressures[stream] = absolute_to_gauge(p_absolute)
        self._received(stream, now, stamp_ns)
        return ''

    def joint(self, names, positions, velocities, now, stamp_ns=0):
        """
        Take a joint state: the entry named ``settings.joint_name`` (position m, velocity m/s).

        Without a velocity the rod velocity is the backward difference of the positions: over
        the header stamps in real time (restarted after a gap), over ``period`` in lockstep.
        """
        name = self.settings.joint_name
        try:
            i = list(names).index(name)
        except ValueError:
            self.counts['wrong_joint_messages'] += 1
            return f'dropped joint_states without joint {name!r} (names: {list(names)})'
        if i >= len(positions) or not _is_number(positions[i]):
            self.counts['dropped_messages'] += 1
            return f'dropped joint_states without a finite position for {name!r}'
        given = i < len(velocities)
        if given and not _is_number(velocities[i]):
            self.counts['dropped_messages'] += 1
            return f'dropped non-finite joint_states velocity {velocities[i]!r}'
        position = positions[i]
        s = self.settings
        why = self._implausible('joint_states', position, now, s.position_min, s.position_max,
                                s.max_position_change, 'm')
        if not why and given and abs(velocities[i]) > s.max_position_change / self.period:
            # A reported velocity must be one the position could have had per sample.
            self.counts['implausible_samples'] += 1
            self.rejected['joint_states'] = (
                f'velocity {velocities[i]:.6g} m/s beyond max_position_change / period '
                f'({s.max_position_change / self.period:.6g} m/s)')
            why = f'rejected implausible joint_states: {self.rejected["joint_states"]}'
        if why:
            return why
        if s.lockstep:
            # One sample per period in lockstep: difference over T exactly.
            v_est = self.velocity.update(position, None)
        else:
            if self.supervisor.is_stale('joint_states', now):
                # Differencing across a gap would invent a velocity: start over.
                self.velocity.reset()
            v_est = self.velocity.update(position, stamp_ns * 1e-9 if stamp_ns > 0 else now)
        self.position = position
        self.v = velocities[i] if given else v_est
        self._received('joint_states', now, stamp_ns)
        return ''

    def target(self, f_d):
        """
        Take a target force (N); one outside the target range is refused, not clamped.

        A refused target (non-finite, negative, or outside ``[target_force_min,
        target_force_max]``) changes nothing: the last valid target stays in force (none: the
        valve stays closed). Returns the refusal ('' when taken), also kept in
        :attr:`target_refusal` until a valid target arrives.
        """
        lo, hi = self.settings.target_range
        if not _is_number(f_d):
            self.counts['dropped_messages'] += 1
            why = f'non-finite target_force {f_d!r}'
        elif not lo <= f_d <= hi:
            self.counts['refused_targets'] += 1
            why = f'target_force {f_d:.6g} N outside the target range [{lo:.6g}, {hi:.6g}] N'
            if f_d < 0.0:
                why += ' (negative: the contact force only pushes, f >= 0)'
        else:
            self.f_d = f_d
            self.target_refusal = ''
            return ''
        held = ('no valid target yet, valve closed' if self.f_d is None
                else f'holding the last valid target {self.f_d:.6g} N')
        self.target_refusal = f'refused {why}; {held}'
        return self.target_refusal

    def _implausible(self, stream, value, now, lo, hi, max_change, unit):
        # A sample outside the bounds, or too far from the last fresh accepted one, is refused
        # before it touches anything: the proxy, the energy window and the velocity estimate.
        why = ''
        if value < lo:
            why = f'{value:.6g} {unit} below the plausible minimum {lo:.6g} {unit}'
        elif value > hi:
            why = f'{value:.6g} {unit} above the plausible maximum {hi:.6g} {unit}'
        else:
            last = self._accepted.get(stream)
            if last is not None and 0.0 <= now - last[1] <= self.settings.sensor_timeout \
                    and abs(value - last[0]) > max_change:
                why = (f'{value:.6g} {unit} jumps {value - last[0]:+.6g} {unit} from '
                       f'{last[0]:.6g} {unit} (more than {max_change:.6g} {unit} per sample)')
        if why:
            self.counts['implausible_samples'] += 1
            self.rejected[stream] = why
            return f'rejected implausible {stream}: {why}'
        self._accepted[stream] = (value, now)
        self.rejected.pop(stream, None)
        return ''

    def _received(self, stream, now, stamp_ns):
        if self.settings.lockstep:
            self._stamps[stream] = stamp_ns
            self.supervisor.received(stream, stamp_ns * 1e-9)
        else:
            self.supervisor.received(stream, now)

    def lockstep_due(self):
        """
        Return the cycle time when every stream holds the same new stamp (lockstep), else None.

        ``t_k = k T`` exactly as ``simulate()`` computes it (the stamp carries k T to the ns).
        """
        ns = None
        for s in self.supervisor.streams:
            got = self._stamps.get(s)
            if got is None or (ns is not None and got != ns):
                return None
            ns = got
        if ns is None or ns <= self._last_step_ns:
            return None
        self._last_step_ns = ns
        period = self.period
        return round(ns * 1e-9 / period) * period

    # ------------------------------------------------------------------ the cycle
    def cycle(self, now):
        """Run one control cycle at ``now`` (s) on the latest inputs; return a :class:`Cycle`."""
        if self.profile is not None:
            self.target(self.profile(now))
        f_d = self.f_d
        decision = self.supervisor.decide(now, WAITING_FOR_TARGET if f_d is None else '')
        if f_d is None:
            f_d = math.nan      # the record says "no target", not an implicit 0 N
        f = force_from_pressures(self.pressures['head_pressure'],
                                 self.pressures['rod_pressure'], self.actuator)
        reason = decision.reason
        if decision.stale:
            notes = [f'{s} (last sample rejected: {self.rejected[s]})'
                     for s in decision.stale if s in self.rejected]
            if notes:
                reason += '; ' + '; '.join(notes)
        return self._control(now, f, f_d, self.v, self.position, decision.active,
                             decision.reset, reason, decision.stale)

    def replay_cycle(self, t, f, f_d, v, active, position=math.nan):
        """
        Run one cycle on recorded inputs (a ``~/state`` row): no sensor handling.

        The proxy is reset where ``active`` turns true, as :meth:`cycle` does.
        """
        was = self.last is not None and self.last.active
        return self._control(t, f, f_d, v, position, active, active and not was,
                             '' if active else 'recorded inactive')

    def _control(self, now, f, f_d, v, position, active, reset, reason, stale=()):
        u, state, fault = 0.0, INITIAL_STATE, ''
        if active:
            try:
                if reset or self._reset_pending:
                    self.algorithm.reset()
                    self._reset_pending = False
                if self._uses_position:
                    u = self.algorithm.step(f, f_d, v, position)
                else:
                    u = self.algorithm.step(f, f_d, v)
                state = self.algorithm.state
                if not (_is_number(u) and -1.0 <= u <= 1.0):
                    raise ValueError(f'command {u!r} outside [-1, 1]')
            except Exception as e:     # noqa: B902 (no input may raise out of a cycle)
                # Fail closed: this cycle commands 0 and the proxy restarts from rest next time.
                u, state = 0.0, INITIAL_STATE
                fault = f'control step failed ({type(e).__name__}: {e}); valve closed (u = 0)'
                self.counts['faults'] += 1
                self._reset_pending = True
            else:
                self.counts['saturated'] += abs(u) >= 1.0
                self.counts['limited'] += state.limited != 0
        self.counts['cycles'] += 1
        algorithm = self.algorithm
        k_used = getattr(algorithm, 'stiffness', math.nan)
        td_used = getattr(algorithm, 'deadtime', math.nan)
        est = self.estimation
        if est is not None:
            # This cycle's data refine the estimates the next cycle uses.
            est.update(f, position, v, state.v_x, active and not fault)
            algorithm.set_estimates(est.stiffness, est.deadtime, est.velocity_ratio)
        self.last = Cycle(now, f_d, f, u, v, position, state, active and not fault,
                          self.supervisor.armed, reason if not fault else fault, fault, stale,
                          k_used, td_used)
        return self.last


def check_extensions(algorithm, params):
    """
    Raise ``ValueError`` when ``params`` switch on an extension ``algorithm`` does not have.

    The first-contact guard and the online estimates extend the paper's law ('paper'); a
    baseline would silently ignore them.
    """
    if algorithm != 'paper':
        on = [name for name in ('first_contact_guard', 'estimate_stiffness',
                                'estimate_deadtime') if getattr(params, name)]
        if on:
            raise ValueError(f"{', '.join(on)} extend(s) algorithm 'paper' only, got "
                             f'algorithm {algorithm!r}')


_ESTIMATION_FIELDS = ('estimate_stiffness', 'estimate_deadtime', 'estimated_stiffness',
                      'estimated_deadtime', 'estimate_range', 'estimate_time_constant',
                      'contact_force_threshold', 'force_deadband', 'period')


def _estimation_changed(old, new):
    return any(getattr(old, n) != getattr(new, n) for n in _ESTIMATION_FIELDS)


def _new_estimation(old, new, algorithm):
    # Another estimator setting continues from the estimates in use (no jump); a new prior
    # restarts from it, as the controller does (ForceController.set_params).
    if not new.estimates:
        return None
    same_priors = (old.estimated_stiffness == new.estimated_stiffness
                   and old.estimated_deadtime == new.estimated_deadtime)
    start = None
    if same_priors and old.estimates:
        start = (algorithm.stiffness if old.estimate_stiffness else new.estimated_stiffness,
                 algorithm.deadtime if old.estimate_deadtime else new.estimated_deadtime,
                 algorithm.velocity_ratio if old.estimate_deadtime else 1.0)
    return Estimation(new, start)


def _is_number(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def settings_fields():
    """Return the names of the :class:`LoopSettings` fields (the node parameters)."""
    return tuple(f.name for f in fields(LoopSettings))
