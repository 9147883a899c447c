"""
The recording side of a bringup run: the rows the run receives, and the trace built from them.

:class:`Recorder` is bringup's own rclpy node (it subscribes to the controller's ``~/state``
and the plant's ``~/truth`` and publishes the target force); every message goes to a
:class:`RowFile` as it arrives, and :func:`build_trace` matches the two topics' rows into a
:class:`~hydro_force_control.sim.simulation.Trace` in chunks, memory-mapped, so the memory of a
run does not grow with its length. Used by :mod:`.bringup_engine`.
"""

from array import array
from dataclasses import fields
import math
from pathlib import Path

from hydro_force_control.control_loop import STATE_FIELDS
from hydro_force_control.ros.interfaces import TRUTH_FIELDS

_ACTIVE = STATE_FIELDS.index('active')


class RowFile:
    """
    Rows of ``width`` float64 values appended to a binary file, ``ROWS_PER_WRITE`` at a time.

    Memory stays bounded by the write buffer however long the run; :meth:`rows` maps the file
    back as an ``(n, width)`` array (read-only memory map, nothing loaded).
    """

    ROWS_PER_WRITE = 2048

    def __init__(self, path, width):
        self.path = Path(path)
        self.width = width
        self.count = 0
        self._buffer = array('d')   # native float64, as np.float64 reads it back
        self._file = open(self.path, 'wb')

    def append(self, values):
        """Append one row (an iterable of exactly ``width`` floats)."""
        self._buffer.extend(values)
        self.count += 1
        if len(self._buffer) >= self.ROWS_PER_WRITE * self.width:
            self.flush()

    def extend(self, block):
        """Append the rows of an ``(n, width)`` numpy array."""
        import numpy as np
        self.flush()
        block.astype(np.float64, copy=False).tofile(self._file)
        self.count += len(block)

    def flush(self):
        """Write the buffered rows to the file."""
        if self._buffer:
            self._buffer.tofile(self._file)
            del self._buffer[:]
        self._file.flush()

    def close(self):
        """Write what is buffered and close the file (idempotent)."""
        if not self._file.closed:
            self.flush()
            self._file.close()

    def rows(self):
        """Return the rows written so far as an ``(n, width)`` float64 array."""
        import numpy as np
        if not self._file.closed:
            self.flush()
        if self.count == 0:
            return np.empty((0, self.width))
        return np.memmap(self.path, dtype=np.float64, mode='r', shape=(self.count, self.width))


class Recorder:
    """
    An rclpy node that records the controller state and the plant truth (and publishes f_d).

    Every message is appended to a :class:`RowFile` in ``directory`` as it arrives (an arrival
    sequence number, then the message's fields), so memory does not grow with the run; a message
    whose length is not its topic's field count is dropped and counted in ``malformed``.
    """

    def __init__(self, context, directory):
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64, Float64MultiArray
        self.node = Node('bringup', context=context)
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.states = RowFile(Path(directory) / 'state.f64', 1 + len(STATE_FIELDS))
        self.truths = RowFile(Path(directory) / 'truth.f64', 1 + len(TRUTH_FIELDS))
        self.first_state = None     # the first ~/state message's fields
        self.first_active = None    # the first one of a controlling (active) cycle
        self.malformed = 0
        self._seq = 0
        self.node.create_subscription(Float64MultiArray, 'controller/state', self._on_state,
                                      reliable)
        self.node.create_subscription(Float64MultiArray, 'plant/truth', self._on_truth,
                                      reliable)
        # The interface table's QoS (transient local): the controller's subscription asks for it.
        from hydro_force_control.ros.nodes.topics import qos
        self.pub_target = self.node.create_publisher(Float64, 'target_force', qos('target'))
        self.Float64 = Float64
        from std_srvs.srv import Trigger
        self.start_client = self.node.create_client(Trigger, 'plant/start')
        self.Trigger = Trigger
        self.state_subscription, self.truth_subscription = list(self.node.subscriptions)[:2]

    def ready(self):
        """Return True when the controller state and plant truth publishers are matched."""
        return (self.state_subscription.get_publisher_count() > 0
                and self.truth_subscription.get_publisher_count() > 0)

    def _record(self, rows, data):
        if len(data) != rows.width - 1:
            self.malformed += 1
            return False
        self._seq += 1
        rows.append((float(self._seq), *data))
        return True

    def _on_state(self, msg):
        if self._record(self.states, msg.data):
            if self.first_state is None:
                self.first_state = list(msg.data)
            if self.first_active is None and msg.data[_ACTIVE] == 1.0:
                self.first_active = list(msg.data)

    def _on_truth(self, msg):
        self._record(self.truths, msg.data)

    def clock_now(self):
        """Return this node's clock (s): the system clock in real time, as the nodes'."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def publish_target(self, value):
        """Publish a target force (N)."""
        self.pub_target.publish(self.Float64(data=float(value)))

    def close(self):
        """Close the row files (the rows stay readable)."""
        self.states.close()
        self.truths.close()


# Trace field -> (topic, field) it is taken from; u_applied is matched separately (see
# build_trace).
_TRACE_SOURCES = {
    't': ('state', 't'), 'f_d': ('state', 'f_d'), 'f': ('state', 'f'), 'v_est': ('state', 'v'),
    'u_cmd': ('state', 'u'), 'v_x_raw': ('state', 'v_x_raw'), 'v_x': ('state', 'v_x'),
    'V_RE': ('state', 'V_RE'), 'V_D': ('state', 'V_D'), 'limited': ('state', 'limited'),
    'p_h': ('truth', 'head_pressure'), 'p_r': ('truth', 'rod_pressure'),
    'position': ('truth', 'position'), 'velocity': ('truth', 'velocity'),
    'hydraulic_force': ('truth', 'hydraulic_force'), 'contact_force': ('truth', 'contact_force'),
    'in_contact': ('truth', 'in_contact'), 'at_relief': ('truth', 'at_relief'),
    'active': ('state', 'active'), 'stiffness_estimate': ('state', 'stiffness_estimate'),
    'deadtime_estimate': ('state', 'deadtime_estimate'),
}
# States matched per pass of build_trace (bounds its working memory).
TRACE_CHUNK = 65536


def build_trace(states, truths, period, lockstep, t0=0.0, directory=None):
    """
    Return a :class:`simulation.Trace` from recorded ``~/state`` and ``~/truth`` rows.

    ``states`` and ``truths`` are ``(n, 1 + fields)`` arrays (an arrival sequence number, then
    the message; :meth:`RowFile.rows`) or lists of ``(seq, wall, fields)``. Lockstep: rows are
    matched by step index (state t = k T; the truth published with step k + 1 carries the
    command applied over [t_k, t_k+1)). Real time: each state takes the last truth received
    before it, and t is relative to ``t0`` (node-clock seconds). The states are matched
    ``TRACE_CHUNK`` at a time; with ``directory`` the trace is written there and memory-mapped,
    so memory stays bounded however long the run.
    """
    import numpy as np
    from hydro_force_control.sim.simulation import Trace
    states, truths = _row_array(states, STATE_FIELDS), _row_array(truths, TRUTH_FIELDS)
    si = {n: 1 + i for i, n in enumerate(STATE_FIELDS)}
    ti = {n: 1 + i for i, n in enumerate(TRUTH_FIELDS)}
    names = [f.name for f in fields(Trace)]
    missing = set(names) - set(_TRACE_SOURCES) - {'u_applied'}
    if missing:
        raise ValueError(f'no source for the trace field(s) {sorted(missing)}')
    if lockstep:
        steps = np.rint(truths[:, ti['t']] / period)
        ok = np.isfinite(steps) & (steps >= 0)
        last = int(steps[ok].max()) if ok.any() else -1
        # Row of the last truth received for each step (-1: none), one spare slot for k + 1.
        by_step = np.full(last + 2, -1, dtype=np.int64)
        np.maximum.at(by_step, steps[ok].astype(np.int64), np.flatnonzero(ok))
    out = _TraceWriter(len(names), directory)
    for lo in range(0, len(states), TRACE_CHUNK):
        s = np.asarray(states[lo:lo + TRACE_CHUNK])
        if lockstep:
            k = np.rint(s[:, si['t']] / period)
            k = np.where(np.isfinite(k) & (k >= 0) & (k <= last), k, -1).astype(np.int64)
            keep = k >= 0
            keep[keep] = by_step[k[keep]] >= 0
            s, k = s[keep], k[keep]
            tr = np.asarray(truths[by_step[k]])
            nxt = by_step[k + 1]
            u_applied = np.full(len(k), math.nan)
            has_next = nxt >= 0
            u_applied[has_next] = np.asarray(truths[nxt[has_next], ti['u_applied']])
            t = s[:, si['t']]
        else:
            j = np.searchsorted(truths[:, 0], s[:, 0], side='left') - 1
            keep = j >= 0
            s, j = s[keep], j[keep]
            tr = np.asarray(truths[j])
            u_applied = tr[:, ti['u_applied']]
            t = s[:, si['t']] - t0
        columns = []
        for name in names:
            if name == 't':
                columns.append(t)
            elif name == 'u_applied':
                columns.append(u_applied)
            else:
                topic, field = _TRACE_SOURCES[name]
                columns.append(s[:, si[field]] if topic == 'state' else tr[:, ti[field]])
        out.append(np.column_stack(columns) if len(t) else np.empty((0, len(names))))
    data = out.finish()
    arrays = {n: data[:, i] for i, n in enumerate(names)}
    for n in ('in_contact', 'at_relief', 'active'):
        arrays[n] = arrays[n].astype(bool)
    arrays['limited'] = arrays['limited'].astype(np.int8)
    return Trace(**arrays)


def _row_array(rows, names):
    """Return recorded rows as an ``(n, 1 + len(names))`` array (lists are converted)."""
    import numpy as np
    if isinstance(rows, np.ndarray):
        return rows
    return np.array([(seq, *data) for seq, _, data in rows],
                    dtype=float).reshape(-1, 1 + len(names))


class _TraceWriter:
    """Trace rows collected in memory, or appended to a file and memory-mapped at the end."""

    def __init__(self, width, directory):
        self.width = width
        self._file = RowFile(Path(directory) / 'trace.f64', width) if directory else None
        self._parts = []

    def append(self, block):
        """Add an ``(n, width)`` block of rows."""
        if self._file is None:
            self._parts.append(block)
        else:
            self._file.extend(block)

    def finish(self):
        """Return all rows as an ``(n, width)`` array."""
        import numpy as np
        if self._file is None:
            return np.concatenate(self._parts) if self._parts else np.empty((0, self.width))
        self._file.close()
        return self._file.rows()


def first_steps(trace, n):
    """Return the first ``n`` samples of ``trace`` (a lockstep run's own steps)."""
    from hydro_force_control.sim.simulation import Trace
    return Trace(**{f.name: getattr(trace, f.name)[:n] for f in fields(Trace)})
