"""
Offline replay of a recording through the controller node's control loop (no ROS import).

:func:`replay_state` recomputes every command from the recorded ``~/state`` inputs (exact);
:func:`replay_sensors` from the raw sensor and target topics as the node would (exact for
lockstep recordings, approximate in real time). Both drive
:class:`~hydro_force_control.control_loop.ControlLoop`, the object the node runs.
"""

from dataclasses import dataclass
import difflib
import math

from hydro_force_control.bag import BagError
from hydro_force_control.control_loop import ControlLoop, LoopSettings
from hydro_force_control.controller import BRANCH_CODES, ControllerParams
from hydro_force_control.hydraulics import ActuatorParams
from hydro_force_control.ros.interfaces import SENSOR_TOPICS, STATE_TOPIC, TARGET_TOPIC
from hydro_force_control.ros.parameters import (build_controller_config, controller_specs,
                                                IGNORED_ROS_PARAMETERS)
import numpy as np

# Topics the replay adds to its output bag, next to the recorded ones.
REPLAY_COMMAND_TOPIC = '/replay/valve_command'
REPLAY_STATE_TOPIC = '/replay/controller/state'


@dataclass(frozen=True)
class ReplayConfig:
    """
    The controller configuration a replay runs (the controller node's, as dataclasses).

    ``options`` are the algorithm's options as ``(name, value)`` pairs.
    """

    controller: ControllerParams
    actuator: ActuatorParams
    loop: LoopSettings = LoopSettings()
    options: tuple = ()

    def make_loop(self, start_time=-math.inf):
        """Return a fresh :class:`ControlLoop` of this configuration."""
        return ControlLoop(self.controller, self.actuator, self.loop, dict(self.options),
                           start_time=start_time)


def replay_config(values):
    """
    Return the :class:`ReplayConfig` of controller parameter ``values`` (ROS names).

    Missing names take the node's defaults; unknown names and invalid values are refused with
    one line, as the controller node refuses them.
    """
    specs = {s.name: s for s in controller_specs()}
    unknown = sorted(set(values) - set(specs) - IGNORED_ROS_PARAMETERS)
    if unknown:
        close = difflib.get_close_matches(unknown[0], list(specs), n=1)
        hint = f' (did you mean {close[0]}?)' if close else ''
        raise BagError(f'unknown controller parameter {unknown[0]}{hint}')
    full = {name: s.default for name, s in specs.items()}
    full.update({k: v for k, v in values.items() if k in specs})
    try:
        cfg = build_controller_config(full)
    except (ValueError, TypeError) as e:
        raise BagError(f'invalid controller parameters: {" ".join(str(e).split())}') from None
    return ReplayConfig(cfg.controller, cfg.actuator, cfg.loop, tuple(sorted(cfg.options.items())))


# --------------------------------------------------------------------------- replay
REPLAY_FIELDS = ('t', 'f_d', 'f', 'v', 'active', 'u_recorded', 'u', 'v_x_raw', 'v_x', 'V_RE',
                 'V_D', 'branch', 'bound_min', 'bound_max', 'limited', 'stiffness_estimate',
                 'deadtime_estimate')


@dataclass
class ReplayResult:
    """
    Per cycle: inputs, recorded and recomputed commands and the controller state (SI units).

    ``stiffness_estimate`` and ``deadtime_estimate`` are the recomputed ``K^_r`` (N/m) and
    ``T^_d`` (s) of each cycle (online estimates when the configuration estimates them).

    ``mode`` is ``'state'`` (inputs from the recorded ``~/state``: exact) or ``'sensors'`` (from
    the raw sensor topics: approximate). ``u_recorded`` is NaN where nothing was recorded.
    """

    mode: str
    columns: dict

    def __len__(self):
        """Return the number of cycles."""
        return len(self.columns['t'])

    def __getattr__(self, name):
        """Return the column ``name``."""
        columns = self.__dict__.get('columns', {})
        if name in columns:
            return columns[name]
        raise AttributeError(name)

    def to_csv(self, path):
        """Write the columns as CSV with a header row."""
        data = np.column_stack([np.asarray(self.columns[n], dtype=float)
                                for n in REPLAY_FIELDS])
        np.savetxt(path, data, delimiter=',', header=','.join(REPLAY_FIELDS), comments='',
                   fmt='%.17g')

    def comparison(self):
        """Return the statistics of ``u - u_recorded`` over the cycles with a recorded u."""
        d = self.columns['u'] - self.columns['u_recorded']
        d = d[np.isfinite(d)]
        if not d.size:
            return {'cycles': len(self), 'compared': 0}
        return {'cycles': len(self), 'compared': int(d.size),
                'max_abs_du': float(np.max(np.abs(d))),
                'rms_du': float(np.sqrt(np.mean(d * d))),
                'identical_fraction': float(np.mean(d == 0.0))}


def _row(cycle, u_recorded):
    c = cycle
    s = c.state
    return (c.t, c.f_d, c.f, c.v, 1.0 if c.active else 0.0, u_recorded, c.u, s.v_x_raw, s.v_x,
            s.V_RE, s.V_D, BRANCH_CODES.get(s.branch, 0.0), s.bound_min, s.bound_max,
            float(s.limited), c.stiffness_estimate, c.deadtime_estimate)


def _result(mode, rows):
    data = np.array(rows, dtype=float).reshape(-1, len(REPLAY_FIELDS))
    return ReplayResult(mode, {n: data[:, i] for i, n in enumerate(REPLAY_FIELDS)})


def replay_state(recording, config):
    """
    Recompute u from the recorded ``~/state`` inputs (f, f_d, v, active) cycle by cycle.

    The state topic carries exactly the doubles the node's control loop fed into the
    algorithm, and the loop resets the proxy when it becomes active, so with the recorded
    parameters the recomputed u equals the recorded u bit for bit (the same code on the same
    doubles). It does not if a state message was lost or parameters were changed during the
    recording.
    """
    st = recording.state()
    loop = config.make_loop()
    rows = []
    for i in range(len(st['t'])):
        c = loop.replay_cycle(st['t'][i], st['f'][i], st['f_d'][i], st['v'][i],
                              st['active'][i] == 1.0, st['position'][i])
        rows.append(_row(c, st['u'][i]))
    return _result('state', rows)


def _events(recording):
    # (time ns, order, kind, index) in the bag's receive order; sensors before a tick with
    # the same timestamp (the node can only use data it has received).
    events = []
    for topic, stream in SENSOR_TOPICS.items():
        s = recording.series[topic]
        events.extend((int(s.t_ns[i]), 0, stream, i) for i in range(len(s)))
    if recording.has(TARGET_TOPIC):
        s = recording.series[TARGET_TOPIC]
        events.extend((int(s.t_ns[i]), 0, 'target', i) for i in range(len(s)))
    return events


def _feed(loop, recording, kind, i, now):
    # One recorded message into the control loop, as the node's subscription callback does.
    s = recording.series[TARGET_TOPIC if kind == 'target' else '/' + kind]
    if kind == 'target':
        loop.target(s.values[i, 0])
    elif kind == 'joint_states':
        position, velocity = s.values[i, 0], s.values[i, 1]
        names = (loop.settings.joint_name,) if math.isfinite(position) else ()
        loop.joint(names, (position,), () if math.isnan(velocity) else (velocity,), now,
                   int(s.stamp_ns[i]))
    else:
        loop.pressure(kind, s.values[i, 0], now, int(s.stamp_ns[i]))


def replay_sensors(recording, config, ticks_ns=None):
    """
    Recompute u from the raw sensor and target topics as the controller node would.

    Real time: each cycle at ``ticks_ns`` (default: the receive times of the recorded
    ``~/state`` messages, else a grid of ``period`` from the first sensor message) uses the
    latest pressures, joint state and target received before it, through the node's control
    loop (plausibility, velocity over the header stamps, supervisor on the receive times).
    Approximate for a live recording: the recorder's receive order is not the controller's
    (DDS latency); exact for a bag played into the node with ``--clock`` when no message is
    due within the DDS latency of a tick. Lockstep (recorded ``lockstep: true``): cycle k
    uses the sensor set stamped k T, as the node does, which is exact. The target comes from
    ``target_force`` or, without it, from the recorded ``~/state`` f_d.
    """
    recording.require(*SENSOR_TOPICS, why='for a replay from the sensor topics')
    period = config.controller.period
    state = recording.state() if recording.has(STATE_TOPIC) else None
    if config.loop.lockstep and state is not None:
        return _replay_lockstep_sensors(recording, config, state)
    if ticks_ns is None:
        if state is not None:
            ticks_ns = recording.series[STATE_TOPIC].t_ns
        else:
            t0 = min(int(recording.series[t].t_ns[0]) for t in SENSOR_TOPICS)
            t1 = max(int(recording.series[t].t_ns[-1]) for t in SENSOR_TOPICS)
            ticks_ns = t0 + np.arange(int((t1 - t0) / (period * 1e9)) + 1, dtype=np.int64) \
                * int(round(period * 1e9))
    ticks_ns = np.asarray(ticks_ns, dtype=np.int64)
    u_rec = np.full(len(ticks_ns), np.nan)
    f_d_state = None
    start_time = -math.inf
    if state is not None and len(state['t']) == len(ticks_ns):
        u_rec = state['u']
        f_d_state = state['f_d']
        # The node's start gate (target_scenario start_time) and arming are not in the sensor
        # topics: the first recorded active cycle stands for them.
        active = np.flatnonzero(state['active'] == 1.0)
        if active.size:
            start_time = int(ticks_ns[active[0]]) * 1e-9
    loop = config.make_loop(start_time)
    events = sorted(_events(recording))
    has_target = recording.has(TARGET_TOPIC)
    rows = []
    j = 0
    for k, tick in enumerate(ticks_ns):
        while j < len(events) and events[j][0] <= tick:
            t_ns, _, kind, i = events[j]
            j += 1
            _feed(loop, recording, kind, i, t_ns * 1e-9)
        if not has_target and f_d_state is not None:
            loop.target(f_d_state[k])
        now = int(tick) * 1e-9
        c = loop.cycle(now)
        if f_d_state is not None:
            c = c._replace(t=state['t'][k])
        rows.append(_row(c, u_rec[k]))
    return _result('sensors', rows)


def _replay_lockstep_sensors(recording, config, state):
    # Lockstep: cycle k runs on the sensor set stamped t_k (ControlLoop.lockstep_due).
    ticks = recording.series[STATE_TOPIC].t_ns
    active = np.flatnonzero(state['active'] == 1.0)
    start_time = state['t'][active[0]] if active.size else -math.inf
    loop = config.make_loop(start_time)
    by_stamp = {}
    for topic, stream in SENSOR_TOPICS.items():
        s = recording.series[topic]
        for i in range(len(s)):
            by_stamp.setdefault(int(s.stamp_ns[i]), {})[stream] = i
    target = recording.series[TARGET_TOPIC] if recording.has(TARGET_TOPIC) else None
    rows = []
    j = 0
    nan = math.nan
    for k in range(len(state['t'])):
        t = state['t'][k]
        found = by_stamp.get(int(round(t * 1e9)), {})
        if len(found) < len(SENSOR_TOPICS):
            rows.append((t, state['f_d'][k], nan, nan, 0.0, state['u'][k], nan, 0.0, 0.0, 0.0,
                         0.0, 0.0, -math.inf, math.inf, 0.0, nan, nan))
            continue
        if target is not None:
            while j < len(target) and target.t_ns[j] <= ticks[k]:
                loop.target(target.values[j, 0])
                j += 1
        else:
            loop.target(state['f_d'][k])
        for stream, i in found.items():
            _feed(loop, recording, stream, i, t)
        due = loop.lockstep_due()
        c = loop.cycle(t if due is None else due)
        rows.append(_row(c, state['u'][k]))
    return _result('sensors', rows)


def replay(recording, config, mode='auto'):
    """Return :func:`replay_state` (``mode`` 'state', or 'auto' with a state topic) or sensors."""
    if mode not in ('auto', 'state', 'sensors'):
        raise ValueError(f"mode must be 'auto', 'state' or 'sensors', got {mode!r}")
    if mode == 'state' or (mode == 'auto' and recording.has(STATE_TOPIC)):
        return replay_state(recording, config)
    return replay_sensors(recording, config)


def replay_metrics(result, config):
    """Return summary figures of a replay: the comparison plus saturation and stabilizer use."""
    c = result.columns
    active = c['active'] == 1.0
    out = {'mode': result.mode, **result.comparison()}
    n = max(int(active.sum()), 1)
    out['active_cycles'] = int(active.sum())
    out['saturation_fraction'] = float(np.sum(np.abs(c['u'][active]) >= 1.0) / n)
    out['stabilizer_limited_fraction'] = float(np.sum(c['limited'][active] != 0.0) / n)
    out['u_rms'] = float(np.sqrt(np.mean(c['u'][active] ** 2))) if active.any() else 0.0
    rec = c['u_recorded'][active]
    rec = rec[np.isfinite(rec)]
    out['u_recorded_rms'] = float(np.sqrt(np.mean(rec ** 2))) if rec.size else math.nan
    out['proxy_viscosity'] = config.controller.proxy_viscosity
    out['proxy_mass'] = config.controller.proxy_mass
    return out
