"""
The package's topics of a bag decoded into arrays, and a recorded run as an offline ``Trace``.

:class:`Recording` reads every package topic (``ros/interfaces.py``) into numpy arrays with the
receive times and header stamps; :func:`recording_trace` aligns them on the controller's
cycles. No ROS import.
"""

from dataclasses import dataclass
import math
from pathlib import Path

from hydro_force_control.bag import BagError
from hydro_force_control.bag.storage import raw_messages, recorded_parameters, topic_qos, typestore
from hydro_force_control.control_loop import JOINT_NAME, STATE_FIELDS
from hydro_force_control.ros.interfaces import (PACKAGE_TOPICS, STATE_TOPIC, TRUTH_FIELDS,
                                                TRUTH_TOPIC)
from hydro_force_control.sensing import absolute_to_gauge
import numpy as np

# --------------------------------------------------------------------------- decoding


@dataclass
class Series:
    """One topic decoded: receive (log) times ``t_ns``, header stamps (0 if none) and values."""

    t_ns: np.ndarray
    stamp_ns: np.ndarray
    values: np.ndarray

    def __len__(self):
        """Return the number of messages."""
        return len(self.t_ns)


def _decode(msgtype, data):
    return typestore().deserialize_cdr(data, msgtype)


def _stamp(msg):
    h = getattr(msg, 'header', None)
    return 0 if h is None else h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


def _value(msgtype, msg, joint_name):
    if msgtype == 'std_msgs/msg/Float64':
        return [msg.data]
    if msgtype == 'sensor_msgs/msg/FluidPressure':
        return [msg.fluid_pressure]
    if msgtype == 'sensor_msgs/msg/JointState':
        # The named joint only (NaN without it: the control loop drops such messages).
        names = list(msg.name)
        i = names.index(joint_name) if joint_name in names else -1
        pos = msg.position[i] if 0 <= i < len(msg.position) else math.nan
        vel = msg.velocity[i] if 0 <= i < len(msg.velocity) else math.nan
        return [pos, vel]
    if msgtype == 'std_msgs/msg/Float64MultiArray':
        return list(msg.data)
    return None


# Which of the package's topics decode into arrays, with their expected types.
ARRAY_TOPICS = {t: m for t, m in PACKAGE_TOPICS.items()
                if m != 'diagnostic_msgs/msg/DiagnosticArray'}


class Recording:
    """
    The package's topics of a bag as arrays (``series[topic]``), plus its recorded parameters.

    Topics missing from the bag are absent from ``series``. A topic of the package's name with
    another type is refused (:class:`BagError`): its content would be misread.
    """

    def __init__(self, path, topics=None, joint_name=JOINT_NAME):
        self.path = Path(path)
        wanted = {t: m for t, m in ARRAY_TOPICS.items() if topics is None or t in topics}
        found = topic_qos(path)
        for topic, (msgtype, _) in found.items():
            if topic in wanted and msgtype != wanted[topic]:
                raise BagError(f'topic {topic} has type {msgtype}, expected {wanted[topic]}')
        rows = {t: ([], [], []) for t in wanted if t in found}
        for topic, msgtype, t, data, _ in raw_messages(path, set(rows)):
            try:
                msg = _decode(msgtype, data)
            except Exception as e:
                raise BagError(f'{str(path)!r}: cannot decode a {msgtype} message on {topic}: '
                               f'{" ".join(str(e).split())}') from None
            value = _value(msgtype, msg, joint_name)
            tt, ss, vv = rows[topic]
            tt.append(t)
            ss.append(_stamp(msg))
            vv.append(value)
        self.series = {}
        for topic, (tt, ss, vv) in rows.items():
            width = max((len(v) for v in vv), default=0)
            values = np.full((len(vv), width), np.nan)
            for i, v in enumerate(vv):
                values[i, :len(v)] = v
            self.series[topic] = Series(np.array(tt, dtype=np.int64),
                                        np.array(ss, dtype=np.int64), values)
        self.parameters = recorded_parameters(path) if self.path.is_dir() else {}

    def has(self, topic):
        """Return True when the bag holds at least one message on ``topic``."""
        return topic in self.series and len(self.series[topic]) > 0

    def require(self, *topics, why=''):
        """Raise :class:`BagError` naming the topics the bag lacks."""
        missing = [t for t in topics if not self.has(t)]
        if missing:
            raise BagError(f'bag {str(self.path)!r} has no messages on {", ".join(missing)}'
                           + (f' (needed {why})' if why else ''))

    def state(self):
        """
        Return the ``~/state`` rows as ``{field: array}`` (``control_loop.STATE_FIELDS``).

        Bags of older versions lack the trailing columns (``position``, the estimates): they
        read as NaN.
        """
        self.require(STATE_TOPIC)
        values = self.series[STATE_TOPIC].values
        if values.shape[1] < STATE_FIELDS.index('position'):
            raise BagError(f'{STATE_TOPIC} rows have {values.shape[1]} values, expected '
                           f'{len(STATE_FIELDS)} ({",".join(STATE_FIELDS)})')
        nan = np.full(len(values), np.nan)
        return {n: values[:, i] if i < values.shape[1] else nan
                for i, n in enumerate(STATE_FIELDS)}


# --------------------------------------------------------------------------- traces, plots
def _latest_before(t_src, t_query):
    # Index of the last source sample with time <= each query time (-1 if none).
    return np.searchsorted(t_src, t_query, side='right') - 1


def recording_trace(recording):
    """
    Return a :class:`~hydro_force_control.sim.simulation.Trace` of a bag's package topics.

    One sample per ``~/state`` message. The truth fields come from ``~/truth``: in a lockstep
    recording (state t on the k T grid) the truth of the same step, otherwise the last truth
    received before the state message; ``u_applied`` from ``valve_command_delayed`` likewise.
    Fields the bag cannot give are NaN.
    """
    from hydro_force_control.sim.simulation import Trace, TRACE_FIELDS
    st = recording.state()
    n = len(st['t'])
    nan = np.full(n, np.nan)
    t_state = recording.series[STATE_TOPIC].t_ns
    cols = {'t': st['t'] - st['t'][0] if n else st['t'], 'f_d': st['f_d'], 'f': st['f'],
            'v_est': st['v'], 'u_cmd': st['u'], 'v_x_raw': st['v_x_raw'], 'v_x': st['v_x'],
            'V_RE': st['V_RE'], 'V_D': st['V_D'], 'limited': st['limited'],
            'stiffness_estimate': st['stiffness_estimate'],
            'deadtime_estimate': st['deadtime_estimate']}
    truth_cols = {'p_h': 'head_pressure', 'p_r': 'rod_pressure', 'position': 'position',
                  'velocity': 'velocity', 'hydraulic_force': 'hydraulic_force',
                  'contact_force': 'contact_force', 'in_contact': 'in_contact',
                  'at_relief': 'at_relief', 'u_applied': 'u_applied'}
    if recording.has(TRUTH_TOPIC):
        tr = recording.series[TRUTH_TOPIC]
        ti = {name: i for i, name in enumerate(TRUTH_FIELDS)}
        period = float(np.median(np.diff(st['t']))) if n > 1 else 0.01
        grid = n > 1 and period > 0 and np.allclose(st['t'] / period,
                                                    np.round(st['t'] / period), atol=1e-6)
        if grid:
            steps = {int(round(x / period)): i for i, x in enumerate(tr.values[:, ti['t']])}
            k = np.round(st['t'] / period).astype(int)
            idx = np.array([steps.get(int(x), -1) for x in k])
            nxt = np.array([steps.get(int(x) + 1, -1) for x in k])
        else:
            idx = _latest_before(tr.t_ns, t_state)
            nxt = idx
        for name, field in truth_cols.items():
            src = idx if name != 'u_applied' else nxt
            col = tr.values[np.maximum(src, 0), ti[field]].astype(float)
            col[src < 0] = np.nan
            cols[name] = col
    # The latest sample of each topic before every controller cycle (nan before the first).
    for topic, name, convert in (('/head_pressure', 'p_h', absolute_to_gauge),
                                 ('/rod_pressure', 'p_r', absolute_to_gauge),
                                 ('/joint_states', 'position', np.copy),
                                 ('/valve_command_delayed', 'u_applied', np.copy)):
        if name not in cols and recording.has(topic):
            s = recording.series[topic]
            i = _latest_before(s.t_ns, t_state)
            col = convert(s.values[np.maximum(i, 0), 0])
            col[i < 0] = np.nan
            cols[name] = col
    arrays = {}
    for name in TRACE_FIELDS:
        col = np.asarray(cols.get(name, nan), dtype=float)
        if name in ('in_contact', 'at_relief'):
            col = np.nan_to_num(col) != 0.0
        elif name == 'active':
            col = st['active'] == 1.0
        elif name == 'limited':
            col = np.nan_to_num(col).astype(np.int8)
        arrays[name] = col
    return Trace(**arrays)
