"""
Start the simulation graph (controller, deadtime relay, plant) without ros2 launch.

The same node table as ``launch/sim.launch.py`` (:mod:`hydro_force_control.ros.nodegraph`): every
node runs as its own process with its params file and the launch-argument overrides. With
``--scenario`` the scenario's controller, actuator, plant and deadtime are written into
params files for the nodes, the target profile is published (real time) or evaluated by the
controller on the plant's clock (``--lockstep``), and at the end the run's metrics are printed
(``metrics.evaluate``), computed from the controller's ``~/state`` and the plant's ``~/truth``.

Examples::

    bringup --duration 10 --target 700
    bringup --scenario config/scenarios/E3.yaml --run 'Td=0.3' --lockstep
    bringup --scenario config/scenarios/E3.yaml --run 'Td=0.6' --lockstep --record run_E3

``--record DIR`` runs ``bag record`` (the package's topics, with the controller's parameters)
as one more process, waits until it has subscribed before the run starts, and stops it after
the nodes, so the bag holds the whole run; a lockstep recording is stamped in simulated time
(the recorder follows the plant's ``/clock``), so a 10 s run is a 10 s bag.

``--single-process`` runs the three nodes in the bringup process instead, on one executor
with bringup's own recorder node (and the bag recorder with ``--record``, which then records
every step before the next one starts): the same node classes with the same parameters, but a
lockstep step then needs no process switch (the fast way to run lockstep; real time works too,
on the SingleThreadedExecutor). Lockstep runs publish synchronously
(``RMW_FASTRTPS_PUBLICATION_MODE=SYNCHRONOUS`` unless set).
"""

import argparse
from array import array
from dataclasses import fields, replace
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

from hydro_force_control.bag import BagError
from hydro_force_control.control_loop import STATE_FIELDS
from hydro_force_control.ros.interfaces import RECORD_REQUIRED, TRUTH_FIELDS
from hydro_force_control.ros.nodegraph import (LAUNCH_ARGUMENTS, NODES, render_params_yaml,
                                               ros_arguments)
from hydro_force_control.ros.parameters import dataclass_specs, PLANT_EXCLUDED
import yaml

_ACTIVE = STATE_FIELDS.index('active')


class BringupError(Exception):
    """The graph could not be started or did not run as asked."""


class Stopped(KeyboardInterrupt):
    """A stop signal (SIGINT, SIGTERM, SIGHUP) reached bringup; ``signal`` is its name."""

    def __init__(self, name):
        super().__init__(name)
        self.signal = name


# SIGINT (Ctrl-C), SIGTERM (kill, a supervisor) and SIGHUP (the terminal closed) stop a run
# the same way. The nodes run in sessions of their own (start_new_session: a Ctrl-C reaches
# bringup only, which stops them in order), so a signal that killed bringup outright would
# leave them running.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _raise_stopped(signum, frame):
    # One stop only: the nodes are now stopped in order (each killed after its timeout), and
    # a second Ctrl-C must not break that off (leaving nodes running) or the summary.
    for sig in STOP_SIGNALS:
        signal.signal(sig, _already_stopping)
    raise Stopped(signal.Signals(signum).name)


def _already_stopping(signum, frame):
    print(f'bringup: {signal.Signals(signum).name} ignored: already stopping (every node is '
          'stopped in order, killed after its timeout)', file=sys.stderr)


def _target_spec(profile):
    if profile.kind == 'steps':
        return {'steps': {'levels': list(profile.levels), 'times': list(profile.times)}}
    return {'chirp': {k: getattr(profile, k) for k in (
        'offset', 'amplitude', 'first_period', 'last_period', 'period_step', 'start')}}


def scenario_params_files(scenario, directory, lockstep):
    """
    Write one params file per node that sets it up as ``scenario``; return ``{node: path}``.

    Every physical field is written explicitly, so the nodes run exactly the scenario's
    dataclasses (the same values ``simulate()`` uses).
    """
    directory = Path(directory)
    # The nodes' own rows, typed as they declare them (a float field is written as a float).
    controller = {s.name: s.default for s in dataclass_specs(scenario.controller)
                  + dataclass_specs(scenario.actuator, 'actuator.')}
    # The scenario's algorithm and its options (``<algorithm>.<option>``, doubles).
    controller['algorithm'] = scenario.algorithm
    controller.update({f'{scenario.algorithm}.{k}': float(v)
                       for k, v in scenario.algorithm_options})
    if lockstep:
        target_file = directory / 'target_scenario.yaml'
        target_file.write_text(yaml.safe_dump({'scenario': {
            'target': _target_spec(scenario.target), 'start_time': scenario.start_time,
            'duration': scenario.duration}}))
        controller['target_scenario'] = str(target_file)
    plant = {s.name: s.default for s in dataclass_specs(scenario.plant)
             if s.name not in PLANT_EXCLUDED}
    plant.update(lockstep_period=scenario.controller.period,
                 lockstep_duration=float(scenario.duration), lockstep_autostart=not lockstep)
    relay = {'deadtime': float(scenario.deadtime), 'period': scenario.controller.period}
    out = {}
    for name, values in (('controller', controller), ('plant', plant),
                         ('deadtime_relay', relay)):
        path = directory / f'{name}.scenario.yaml'
        path.write_text(render_params_yaml(name, values))
        out[name] = path
    return out


def start_nodes(arguments, extra_files=None, log_dir=None):
    """Start the three node processes; return ``{name: Popen}``."""
    procs = {}
    for entry in NODES:
        extra = [extra_files[entry.name]] if extra_files and entry.name in extra_files else []
        cmd = [sys.executable, '-m', entry.module] + ros_arguments(entry, arguments, extra)
        out = None
        if log_dir is not None:
            out = open(Path(log_dir) / f'{entry.name}.log', 'w')
        procs[entry.name] = subprocess.Popen(cmd, env=os.environ.copy(), stdout=out,
                                             stderr=subprocess.STDOUT if out else None,
                                             start_new_session=True)
        if out is not None:
            out.close()
    return procs


# The node class of each nodegraph.NODES module (for --single-process).
NODE_CLASSES = {'controller': 'ControllerNode', 'deadtime_relay': 'DeadtimeRelayNode',
                'plant': 'PlantNode'}


def create_nodes(context, arguments, extra_files=None):
    """
    Create the three nodes in this process on ``context``; return ``{name: node}``.

    Each node gets the command line its process would get (params files and overrides of
    ``nodegraph.ros_arguments``) as its own ``cli_args``, checked first as the node process
    checks it (``paramcheck.check_arguments``). An invalid one raises :class:`BringupError`
    naming the node; nodes already created are destroyed.
    """
    from importlib import import_module
    from hydro_force_control.ros.nodes.common import ConfigError
    from hydro_force_control.ros.paramcheck import check_arguments, ParamsError
    from hydro_force_control.ros.parameters import NODE_SPECS
    from rclpy.exceptions import ParameterException
    nodes = {}
    try:
        for entry in NODES:
            extra = [extra_files[entry.name]] if extra_files and entry.name in extra_files \
                else []
            cli = ros_arguments(entry, arguments, extra)
            try:
                check_arguments([entry.executable] + cli, entry.name, NODE_SPECS[entry.name]())
                cls = getattr(import_module(entry.module), NODE_CLASSES[entry.name])
                nodes[entry.name] = cls(context=context, cli_args=cli)
            except (ParamsError, ConfigError, ParameterException) as e:
                raise BringupError(f'{entry.name}: {" ".join(str(e).split())}') from None
        # One process: the highest realtime_priority a node asks for applies to all of it.
        from hydro_force_control.ros.nodes.common import set_realtime_priority
        priority, name = max((n.get_parameter('realtime_priority').value, k)
                             for k, n in nodes.items())
        try:
            set_realtime_priority(priority)
        except ConfigError as e:
            raise BringupError(f'{name}: {e}') from None
    except BaseException:
        for node in nodes.values():
            node.destroy_node()
        raise
    return nodes


def start_recorder(directory, log_dir=None, use_sim_time=False):
    """
    Start ``bag record -o directory`` (the package's topics) as a child process.

    ``use_sim_time``: stamp the messages with the ``/clock`` time (lockstep: simulated time).
    """
    from hydro_force_control.bag.storage import check_output_dir
    check_output_dir(directory)
    out = open(Path(log_dir) / 'bag_record.log', 'w') if log_dir is not None else None
    cmd = [sys.executable, '-m', 'hydro_force_control.tools.bag', 'record', '-o', str(directory)]
    if use_sim_time:
        cmd.append('--use-sim-time')
    proc = subprocess.Popen(cmd, env=os.environ.copy(),
                            stdout=out if out else subprocess.DEVNULL,
                            stderr=subprocess.STDOUT if out else None, start_new_session=True)
    if out is not None:
        out.close()
    return proc


def recorder_subscribed(node, topics=RECORD_REQUIRED, name='bag_recorder'):
    """Return True when the recorder node has subscribed to every topic of ``topics``."""
    return all(any(i.node_name == name for i in node.get_subscriptions_info_by_topic(t))
               for t in topics)


def stop_nodes(procs, timeout=10.0):
    """SIGINT every process, wait, kill stragglers; return ``{name: exit code}``."""
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    codes = {}
    for name, p in procs.items():
        try:
            codes[name] = p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            codes[name] = p.wait(timeout=5.0)
    return codes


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
        from hydro_force_control.ros.nodes.common import qos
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
        raise BringupError(f'no source for the trace field(s) {sorted(missing)}')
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


def run(arguments, scenario=None, duration=None, target=None, lockstep=False, log_dir=None,
        startup_timeout=20.0, progress=None, record=None, single_process=False):
    """
    Run the graph and return ``(trace or None, metrics dict or None, exit codes)``.

    ``arguments``: launch arguments (name -> string). ``duration`` (s of sim/node time)
    defaults to the scenario's. ``target`` (N) is published once per 0.1 s when no scenario
    profile is given. ``record``: a bag directory to record the run into (exit code under
    ``bag_record``). ``single_process``: the nodes run in this process (:func:`create_nodes`)
    on one executor with the recorder; their exit codes are 0 when they ran to the end.

    The controller state and the plant truth go to files in a temporary directory as they
    arrive (:class:`Recorder`), and the trace is built from them in chunks and memory-mapped
    (:func:`build_trace`), so the memory of a run does not grow with its length.
    """
    if lockstep and scenario is None:
        raise BringupError('--lockstep needs --scenario (the target must be a function of time)')
    if scenario is not None and scenario.command is not None:
        raise BringupError('open-loop command scenarios (E0) run offline only')
    if duration is None:
        duration = scenario.duration if scenario is not None else math.inf
    if scenario is not None and duration != scenario.duration:
        scenario = replace(scenario, duration=float(duration))
    arguments = dict(arguments)
    arguments['lockstep'] = 'true' if lockstep else arguments.get('lockstep', 'false')
    # Params files of the scenario, and the run's rows as they arrive (see Recorder).
    tmp = tempfile.TemporaryDirectory(prefix='hfc_bringup_')
    saved = os.environ.get(PUBLICATION_MODE)
    try:
        if lockstep:
            _synchronous_publication()
        return _run_in(tmp.name, arguments, scenario, duration, target, lockstep, log_dir,
                       startup_timeout, progress, record, single_process)
    finally:
        if saved is None:
            os.environ.pop(PUBLICATION_MODE, None)     # this process goes on (tests, bench)
        # The returned trace is memory-mapped from this directory: an unlinked file stays
        # readable while it is mapped.
        tmp.cleanup()


def _run_in(directory, arguments, scenario, duration, target, lockstep, log_dir,
            startup_timeout, progress, record, single_process):
    run.interrupted = None
    import rclpy
    from hydro_force_control.ros.nodes.common import (add_to_executor, ConfigError,
                                                      executor_kind, freeze_startup_objects,
                                                      make_executor)
    from rclpy.context import Context
    try:
        # The lockstep graph's executor (common.executor_kind), also for this process's nodes.
        kind = executor_kind(lockstep)
    except ConfigError as e:
        raise BringupError(str(e)) from None
    extra = None
    if scenario is not None:
        arguments['deadtime'] = repr(float(scenario.deadtime))
        arguments.setdefault('environment', scenario.plant.environment)
        arguments['environment'] = scenario.plant.environment
        extra = scenario_params_files(scenario, directory, lockstep)
    context = Context()
    rclpy.init(context=context, args=[])
    executor = make_executor(kind, context)
    recorder = Recorder(context, directory)
    add_to_executor(executor, kind, recorder.node)
    bag = None
    in_process_bag = None     # (writer, BagRecorder) of --single-process --record
    nodes = {}
    try:
        if record is not None and not single_process:
            bag = start_recorder(record, log_dir, use_sim_time=lockstep)
        if single_process:
            nodes = create_nodes(context, arguments, extra)
            for node in nodes.values():
                add_to_executor(executor, kind, node)
            if record is not None:
                in_process_bag = _in_process_recorder(context, record, lockstep)
                add_to_executor(executor, kind, in_process_bag[1].node)
            freeze_startup_objects()     # as a node process does (common.py)
    except BaseException:
        if bag is not None:
            stop_nodes({'bag_record': bag})
        if in_process_bag is not None:
            from hydro_force_control.bag.rosio import finish_recording
            finish_recording(*in_process_bag, record)
        for node in nodes.values():
            node.destroy_node()
        executor.remove_node(recorder.node)
        recorder.node.destroy_node()
        recorder.close()
        rclpy.try_shutdown(context=context)
        raise
    procs = {} if single_process else start_nodes(arguments, extra, log_dir)
    period = scenario.controller.period if scenario is not None else 0.01
    try:
        deadline = time.monotonic() + startup_timeout
        if bag is not None or in_process_bag is not None:
            # The bag must hold the run from its first step: wait for the recorder.
            while not recorder_subscribed(recorder.node):
                executor.spin_once(timeout_sec=0.05)
                if bag is not None and bag.poll() is not None:
                    raise BringupError(f'the recorder exited (code {bag.returncode})')
                if time.monotonic() > deadline:
                    raise BringupError('the recorder did not subscribe to the topics')
        if lockstep:
            # Subscribe before the first step: state and truth are volatile topics.
            while not (recorder.ready() and recorder.start_client.service_is_ready()):
                executor.spin_once(timeout_sec=0.05)
                if time.monotonic() > deadline:
                    raise BringupError('the nodes did not come up for lockstep')
            recorder.start_client.call_async(recorder.Trigger.Request())
        # Real time: the scenario's clock starts when the loop controls (every node up and
        # every sensor fresh), so no step of the profile falls into the start-up. The controller
        # waits for a target before it controls: the first value goes out now (transient local,
        # so the controller gets it whenever it subscribes).
        first = None if lockstep else (scenario.target(0.0) if scenario is not None else target)
        if first is not None:
            recorder.publish_target(first)
        while (recorder.first_state is None if lockstep else
               (recorder.first_active is None or recorder.truths.count == 0)):
            executor.spin_once(timeout_sec=0.05)
            dead = [n for n, p in procs.items() if p.poll() is not None]
            if dead:
                raise BringupError(f'node(s) exited during startup: {", ".join(dead)}')
            if time.monotonic() > deadline:
                raise BringupError(f'no active controller state within {startup_timeout} s')
        wall0 = time.monotonic()
        if lockstep:
            t0 = recorder.first_state[0]
        else:
            # The scenario's clock starts now, and the trace's time base must be the same
            # instant on the controller's clock (its ~/state stamps are node time, the system
            # clock in real time, as this node's). The first active state's stamp is not that:
            # DDS discovery can deliver the first truth a second after it (measured 1.09 and
            # 1.16 s), and every profile edge then lay that much after its plateau's start.
            t0 = recorder.clock_now()
        steps = int(round(duration / period)) if math.isfinite(duration) else None
        last_pub, last_value = -math.inf, None
        try:
            while True:
                executor.spin_once(timeout_sec=0.01)
                now_wall = time.monotonic()
                if lockstep:
                    if recorder.states.count >= steps and recorder.truths.count > steps:
                        break
                    if now_wall - wall0 > max(60.0, duration * 2.0):
                        raise BringupError('lockstep run stalled')
                else:
                    if now_wall - wall0 >= duration:
                        break
                    # The profile on the trace's clock (t = node time - t0).
                    elapsed = recorder.clock_now() - t0
                    value = (scenario.target(elapsed) if scenario is not None else target)
                    # A new level goes out at once (an edge is not held back to the next 20 ms
                    # repetition); the repetitions cover a lost sample and a late subscriber.
                    if value is not None and (value != last_value
                                              or now_wall - last_pub >= 0.02):
                        recorder.publish_target(value)
                        last_pub, last_value = now_wall, value
                if progress is not None:
                    progress(recorder)
                dead = [n for n, p in procs.items() if p.poll() is not None]
                if dead:
                    raise BringupError(f'node(s) exited: {", ".join(dead)}')
        except Stopped as e:
            # A stop signal (main's handler) ends the run where it is: the nodes stop below
            # and the summary covers the steps that ran.
            run.interrupted = e.signal
        for _ in range(20):     # the last messages in flight
            executor.spin_once(timeout_sec=0.01)
    finally:
        codes = stop_nodes(procs)
        for name, node in nodes.items():
            executor.remove_node(node)
            node.destroy_node()
            codes[name] = 0     # ran to the end (a failure raised out of the loop)
        if bag is not None:
            # The recorder closes its bag (chunks, summary, metadata) before it exits: on a
            # loaded machine that can take longer than a node's stop.
            codes.update(stop_nodes({'bag_record': bag}, timeout=30.0))
        if in_process_bag is not None:
            from hydro_force_control.bag.rosio import finish_recording
            executor.remove_node(in_process_bag[1].node)
            finish_recording(*in_process_bag, record)
            codes['bag_record'] = 0
        executor.remove_node(recorder.node)
        recorder.node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        if nodes:
            import gc
            gc.unfreeze()       # this process goes on (a caller of run()): collect as before
        rclpy.try_shutdown(context=context)
        recorder.close()
    trace = build_trace(recorder.states.rows(), recorder.truths.rows(), period, lockstep, t0,
                        directory=directory)
    metrics = None
    if scenario is not None:
        if lockstep:
            trace = _first_steps(trace, int(round(duration / period)))
        from hydro_force_control.study.metrics import evaluate
        try:
            metrics = evaluate(trace, scenario)
        except ValueError as e:     # e.g. a run too short for a plateau's steady window
            metrics = {'error': f'metrics not computed: {e}'}
    run.wall_time = time.monotonic() - wall0
    run.malformed = recorder.malformed
    # An interrupted run has no expected message count.
    run.bag_missing = (_bag_missing(record, steps)
                       if record is not None and lockstep and not run.interrupted else {})
    return trace, metrics, codes


PUBLICATION_MODE = 'RMW_FASTRTPS_PUBLICATION_MODE'


def _synchronous_publication():
    # Fast DDS publishes in the caller's thread instead of handing each sample to its
    # asynchronous writer thread (rmw_fastrtps' default): a lockstep step is a chain of
    # publishes, and the hand-over costs a thread switch each. Measured: CPU per step 2.5 ->
    # 1.5 ms over three processes, 0.85 -> 0.4 ms in one, and no bag loss in one. Read by rmw
    # at init, so it is set before it for this process and for the nodes and recorder it
    # starts; a value the user set is kept.
    os.environ.setdefault(PUBLICATION_MODE, 'SYNCHRONOUS')


def _in_process_recorder(context, record, lockstep):
    """Return (writer, BagRecorder) recording into ``record`` on this process's context."""
    from hydro_force_control.bag import rosio, storage
    writer = storage.BagWriter(record)
    try:
        return writer, rosio.BagRecorder(context, writer, use_sim_time=lockstep)
    except BaseException:
        writer.close()
        raise


def _bag_missing(record, steps):
    """Return ``{topic: messages missing}`` of a lockstep bag of ``steps`` steps ({} if none)."""
    from hydro_force_control.bag import storage
    try:
        topics = storage.bag_info(record)['topics']
    except BagError:
        return {}
    missing = {}
    for topic in RECORD_REQUIRED:
        # One message per step; the plant's truth once more (the state after the last step).
        expected = steps + 1 if topic == '/plant/truth' else steps
        got = topics.get(topic, (None, 0))[1]
        if got < expected:
            missing[topic] = expected - got
    return missing


def _first_steps(trace, n):
    from hydro_force_control.sim.simulation import Trace
    return Trace(**{f.name: getattr(trace, f.name)[:n] for f in fields(Trace)})


def _parser():
    p = argparse.ArgumentParser(prog='bringup', description=__doc__.split('\n\n')[0])
    p.add_argument('--scenario', help='scenario or experiment YAML (an experiment file needs '
                   '--run)')
    p.add_argument('--run', metavar='LABEL', help='the run of an experiment file to bring up '
                   "(e.g. --scenario config/scenarios/E3.yaml --run 'Td=0.3')")
    p.add_argument('--estimated-deadtime', type=float, metavar='S',
                   help='T^_d of the controller (default with --deadtime: the same value)')
    p.add_argument('--lockstep', action='store_true',
                   help='deterministic lockstep run on the plant clock (needs --scenario)')
    p.add_argument('--duration', type=float, help='run length, s (default: from the scenario)')
    p.add_argument('--target', type=float, help='constant target force to publish, N')
    p.add_argument('--trace-out', help='write the recorded trace as CSV')
    p.add_argument('--log-dir', help='write the output of each node to <dir>/<node>.log')
    p.add_argument('--record', metavar='DIR', help='record the run into a bag (new directory)')
    p.add_argument('--single-process', action='store_true',
                   help='run the three nodes in this process on one executor (fast lockstep)')
    for name, (default, text) in LAUNCH_ARGUMENTS.items():
        if name == 'lockstep':
            continue
        p.add_argument('--' + name.replace('_', '-'), dest=name, default=default, help=text)
    return p


def load_scenario(path, run=None):
    """
    Return the scenario of a scenario file, or of the run labelled ``run`` of an experiment.

    An experiment file has ``runs:``; ``ValueError`` names the labels when ``run`` is missing
    or unknown, so an experiment file never runs its base block by mistake.
    """
    from hydro_force_control.sim.scenario import Scenario
    from hydro_force_control.study.experiments import load_experiment
    from hydro_force_control.yamlio import load_yaml
    spec = load_yaml(path)
    if 'runs' not in spec:
        if run is not None:
            raise ValueError(f'{path} has no runs; --run {run!r} does not apply')
        return Scenario.from_yaml(path)
    experiment = load_experiment(path)
    labels = [label for label, _ in experiment.runs]
    if run is None:
        raise ValueError(f'{path} is an experiment file with runs {labels}: choose one with '
                         '--run LABEL')
    for label, scenario in experiment.runs:
        if label == run:
            return scenario
    raise ValueError(f'{path} has no run {run!r}; its runs: {labels}')


def strict_json(value):
    """
    Return ``value`` with every non-finite float as None (JSON null), recursively.

    ``NaN`` is not JSON (``jq`` and strict parsers refuse it); a metric that does not exist
    for a run (a plateau that never settled) is null.
    """
    if isinstance(value, dict):
        return {str(k): strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, (bool, int, str)) or value is None:
        return value
    try:
        return strict_json(float(value))   # numpy scalars
    except (TypeError, ValueError):
        return str(value)


def main(argv=None):
    """Run ``bringup``; return an exit code (0 when every node exited 0)."""
    args = _parser().parse_args(argv)
    for sig in STOP_SIGNALS:
        signal.signal(sig, _raise_stopped)
    scenario = None
    try:
        if args.scenario:
            scenario = load_scenario(args.scenario, args.run)
            if args.deadtime:
                # The relay's deadtime and, unless given apart, the controller's estimate of it
                # (T^_d = T_d, as the paper's E3): a mismatch is E4 and must be asked for.
                estimate = (args.estimated_deadtime if args.estimated_deadtime is not None
                            else float(args.deadtime))
                scenario = replace(scenario, deadtime=float(args.deadtime), controller=replace(
                    scenario.controller, estimated_deadtime=estimate))
            elif args.estimated_deadtime is not None:
                scenario = replace(scenario, controller=replace(
                    scenario.controller, estimated_deadtime=args.estimated_deadtime))
            if args.environment:
                from hydro_force_control.sim.plant import PlantParams
                scenario = replace(scenario, plant=PlantParams.preset(
                    args.preset or 'paper_lab', environment=args.environment))
        if scenario is not None:
            c = scenario.controller
            print(f'bringup: {scenario.name}: deadtime {scenario.deadtime:g} s, T^_d '
                  f'{c.estimated_deadtime:g} s, {scenario.algorithm} (stabilizer '
                  f'{"on" if c.stabilizer_enabled else "off"}), plant '
                  f'{args.preset or "of the scenario"}, {scenario.plant.environment}, '
                  f'{args.duration if args.duration is not None else scenario.duration:g} s',
                  file=sys.stderr)
        if scenario is None and args.duration is None:
            args.duration = math.inf
        arguments = {k: getattr(args, k) for k in LAUNCH_ARGUMENTS if k != 'lockstep'}
        trace, metrics, codes = run(arguments, scenario, args.duration, args.target,
                                    args.lockstep, args.log_dir, record=args.record,
                                    single_process=args.single_process)
    except KeyboardInterrupt as e:
        # Before the run (start-up) or after it (the trace): no summary to print.
        print(f'bringup: stopped by {getattr(e, "signal", "SIGINT")}; every node was stopped, '
              'no summary', file=sys.stderr)
        return 0
    except (BringupError, ValueError, OSError, BagError) as e:
        print(f'bringup: error: {e}', file=sys.stderr)
        return 2
    if args.trace_out:
        trace.to_csv(args.trace_out)
    summary = {'samples': len(trace), 'wall_time_s': round(run.wall_time, 3),
               'exit_codes': codes}
    if run.interrupted:
        summary['interrupted'] = run.interrupted
        print(f'bringup: stopped by {run.interrupted} after {run.wall_time:.1f} s of the run; '
              'every node was stopped, the summary covers what ran', file=sys.stderr)
    if run.malformed:
        summary['malformed_messages_dropped'] = run.malformed
    if run.bag_missing:
        summary['bag_messages_missing'] = run.bag_missing
        print(f'bringup: warning: the bag {args.record} lacks messages the run published '
              f'({", ".join(f"{t}: {n}" for t, n in run.bag_missing.items())}): the recorder '
              'fell behind a lockstep run faster than it can write (--single-process records '
              'in step)', file=sys.stderr)
    if len(trace):
        summary['final_force_n'] = float(trace.f[-1])
        summary['final_target_n'] = float(trace.f_d[-1])
    if args.record:
        summary['bag'] = args.record
    lag = (metrics or {}).get('target_lag_max', 0.0)
    from hydro_force_control.study.metrics import TARGET_LAG_MAX
    if lag > TARGET_LAG_MAX:
        print(f'bringup: warning: a target step reached the controller {lag:.3f} s after its '
              f'edge (more than {TARGET_LAG_MAX:g} s): the machine is too loaded for the '
              'real-time run; its settling times include the delay', file=sys.stderr)
    if metrics is not None:
        summary['metrics'] = {k: v for k, v in metrics.items() if not isinstance(v, list)}
    print(json.dumps(strict_json(summary), indent=2, allow_nan=False))
    return 0 if all(c == 0 for c in codes.values()) else 1


if __name__ == '__main__':
    raise SystemExit(main())
