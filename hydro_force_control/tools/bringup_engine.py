"""
The engine of ``bringup``: start the simulation graph, drive a run, return its result as data.

The same node table as ``launch/sim.launch.py`` (:mod:`hydro_force_control.ros.nodegraph`):
every node runs as its own process with its params file and the launch-argument overrides, or,
with ``single_process``, all three on one executor in this process. :func:`run` returns a
:class:`RunResult` (the trace, the metrics of a scenario run, the exit codes, the wall time,
and what went wrong on the way: a stop signal, malformed messages, messages a bag lacks); the
command line (:mod:`.bringup`) only parses its arguments and prints that result.

It lives in ``tools`` and not in ``ros``: a run records its bag with the bag package
(``ros`` may not import ``bag``, see ``test/package/test_architecture.py``).
"""

from dataclasses import dataclass, field, replace
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time
from typing import TYPE_CHECKING

from hydro_force_control.bag import BagError
from hydro_force_control.ros.interfaces import RECORD_REQUIRED
from hydro_force_control.ros.nodegraph import NODES, render_params_yaml, ros_arguments
from hydro_force_control.ros.parameters import dataclass_specs, PLANT_EXCLUDED
from hydro_force_control.tools.bringup_recording import build_trace, first_steps, Recorder
import yaml

if TYPE_CHECKING:      # numpy and the simulation load when a run builds its trace
    from hydro_force_control.sim.simulation import Trace


class BringupError(Exception):
    """The graph could not be started or did not run as asked."""


class Stopped(KeyboardInterrupt):
    """
    A stop signal reached the run; ``signal`` is its name (e.g. ``'SIGTERM'``).

    Raised by the caller's signal handler (the command line installs one): during the run it
    ends the run where it is, the nodes are stopped in order, and the result covers what ran
    (:attr:`RunResult.interrupted`); before or after the run it propagates.
    """

    def __init__(self, name):
        super().__init__(name)
        self.signal = name


@dataclass
class RunResult:
    """
    What one :func:`run` gives back.

    ``trace``: the recorded :class:`~hydro_force_control.sim.simulation.Trace` (memory-mapped).
    ``metrics``: ``study.metrics.evaluate`` of a scenario run (``{'error': why}`` when they
    could not be computed), None without a scenario. ``exit_codes``: ``{process: code}`` (0 for
    an in-process node that ran to the end). ``wall_time``: seconds of the run proper (from
    the start of the scenario's clock). ``interrupted``: the name of the stop signal that ended
    the run early, else None. ``malformed``: messages of a wrong length dropped by the
    recorder. ``bag_missing``: ``{topic: messages}`` a lockstep bag lacks ({} when complete or
    not checked).
    """

    trace: 'Trace'
    metrics: dict | None
    exit_codes: dict
    wall_time: float
    interrupted: str | None = None
    malformed: int = 0
    bag_missing: dict = field(default_factory=dict)

    @property
    def ok(self):
        """Return True when every process exited 0."""
        return all(c == 0 for c in self.exit_codes.values())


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
    from hydro_force_control.ros.nodes.errors import ConfigError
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
        from hydro_force_control.ros.nodes.process import set_realtime_priority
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


def run(arguments, scenario=None, duration=None, target=None, lockstep=False, log_dir=None,
        startup_timeout=20.0, progress=None, record=None, single_process=False):
    """
    Run the graph; return its :class:`RunResult`.

    ``arguments``: launch arguments (name -> string). ``duration`` (s of sim/node time)
    defaults to the scenario's. ``target`` (N) is published every 20 ms when no scenario
    profile is given. ``lockstep``: the plant steps the graph on its own clock (needs a
    scenario). ``record``: a bag directory to record the run into (exit code under
    ``bag_record``). ``single_process``: the nodes run in this process (:func:`create_nodes`)
    on one executor with the recorder. ``progress(recorder)`` is called once per loop pass.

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
        graph = _Graph(tmp.name, arguments, scenario, lockstep, log_dir, record, single_process)
        return graph.run(duration, target, startup_timeout, progress)
    finally:
        if saved is None:
            os.environ.pop(PUBLICATION_MODE, None)     # this process goes on (tests, bench)
        # The returned trace is memory-mapped from this directory: an unlinked file stays
        # readable while it is mapped.
        tmp.cleanup()


class _Graph:
    """
    One run's graph, started in order by :meth:`start` and stopped in order by :meth:`stop`.

    Its context, executor, recorder node, nodes (processes or in-process) and bag recorder.

    The four modes are two independent choices: lockstep or real time (how :meth:`run` waits
    for the start and drives the run), and node processes or ``single_process`` (what
    :meth:`start` and :meth:`stop` manage).
    """

    def __init__(self, directory, arguments, scenario, lockstep, log_dir, record,
                 single_process):
        from hydro_force_control.ros.nodes.executors import executor_kind
        from hydro_force_control.ros.nodes.errors import ConfigError
        try:
            # The lockstep graph's executor (executors.executor_kind), also for this process.
            self.kind = executor_kind(lockstep)
        except ConfigError as e:
            raise BringupError(str(e)) from None
        self.directory, self.scenario, self.lockstep = directory, scenario, lockstep
        self.log_dir, self.record, self.single_process = log_dir, record, single_process
        self.arguments = arguments
        self.extra = None
        if scenario is not None:
            arguments['deadtime'] = repr(float(scenario.deadtime))
            arguments['environment'] = scenario.plant.environment
            self.extra = scenario_params_files(scenario, directory, lockstep)
        self.period = scenario.controller.period if scenario is not None else 0.01
        self.procs, self.nodes = {}, {}
        self.bag = None               # the `bag record` process
        self.in_process_bag = None    # (writer, BagRecorder) of single_process with a record
        self.interrupted = None

    # -- start and stop ---------------------------------------------------------------------

    def start(self):
        """Create the context, executor and recorder, then the bag recorder and the nodes."""
        import rclpy
        from hydro_force_control.ros.nodes.executors import add_to_executor, make_executor
        from hydro_force_control.ros.nodes.process import freeze_startup_objects
        from rclpy.context import Context
        self.context = Context()
        rclpy.init(context=self.context, args=[])
        self.executor = make_executor(self.kind, self.context)
        self.recorder = Recorder(self.context, self.directory)
        add_to_executor(self.executor, self.kind, self.recorder.node)
        try:
            if self.record is not None and not self.single_process:
                self.bag = start_recorder(self.record, self.log_dir, use_sim_time=self.lockstep)
            if self.single_process:
                self.nodes = create_nodes(self.context, self.arguments, self.extra)
                for node in self.nodes.values():
                    add_to_executor(self.executor, self.kind, node)
                if self.record is not None:
                    self.in_process_bag = _in_process_recorder(self.context, self.record,
                                                               self.lockstep)
                    add_to_executor(self.executor, self.kind, self.in_process_bag[1].node)
                freeze_startup_objects()     # as a node process does (ros.nodes.process)
            else:
                self.procs = start_nodes(self.arguments, self.extra, self.log_dir)
        except BaseException:
            self._abort()
            raise

    def _abort(self):
        # A start that failed half-way: nothing ran, no exit codes to collect.
        import rclpy
        if self.bag is not None:
            stop_nodes({'bag_record': self.bag})
        stop_nodes(self.procs)
        if self.in_process_bag is not None:
            from hydro_force_control.bag.rosio import finish_recording
            finish_recording(*self.in_process_bag, self.record)
        for node in self.nodes.values():
            node.destroy_node()
        self.executor.remove_node(self.recorder.node)
        self.recorder.node.destroy_node()
        self.recorder.close()
        rclpy.try_shutdown(context=self.context)

    def stop(self):
        """Stop everything in order; return ``{name: exit code}``."""
        import rclpy
        executor = self.executor
        codes = stop_nodes(self.procs)
        for name, node in self.nodes.items():
            executor.remove_node(node)
            node.destroy_node()
            codes[name] = 0     # ran to the end (a failure raised out of the loop)
        if self.bag is not None:
            # The recorder closes its bag (chunks, summary, metadata) before it exits: on a
            # loaded machine that can take longer than a node's stop.
            codes.update(stop_nodes({'bag_record': self.bag}, timeout=30.0))
        if self.in_process_bag is not None:
            from hydro_force_control.bag.rosio import finish_recording
            executor.remove_node(self.in_process_bag[1].node)
            finish_recording(*self.in_process_bag, self.record)
            codes['bag_record'] = 0
        executor.remove_node(self.recorder.node)
        self.recorder.node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        if self.nodes:
            import gc
            gc.unfreeze()       # this process goes on (a caller of run()): collect as before
        rclpy.try_shutdown(context=self.context)
        self.recorder.close()
        return codes

    def _check_alive(self, when=''):
        dead = [n for n, p in self.procs.items() if p.poll() is not None]
        if dead:
            raise BringupError(f'node(s) exited{when}: {", ".join(dead)}')

    # -- the run ----------------------------------------------------------------------------

    def run(self, duration, target, startup_timeout, progress):
        """Start, wait for the loop, drive it for ``duration``, stop; return the result."""
        self.start()
        steps = int(round(duration / self.period)) if math.isfinite(duration) else None
        try:
            if not self.lockstep:
                # The controller waits for a target before it controls: the first value goes
                # out now (transient local: it reaches the controller whenever it subscribes).
                first = self.scenario.target(0.0) if self.scenario is not None else target
                if first is not None:
                    self.recorder.publish_target(first)
            t0 = self._wait_for_start(startup_timeout)
            wall0 = time.monotonic()
            try:
                if self.lockstep:
                    self._drive_lockstep(duration, steps, wall0, progress)
                else:
                    self._drive_real_time(duration, target, t0, wall0, progress)
            except Stopped as e:
                # A stop signal (the caller's handler) ends the run where it is: the nodes
                # stop below and the result covers the steps that ran.
                self.interrupted = e.signal
            for _ in range(20):     # the last messages in flight
                self.executor.spin_once(timeout_sec=0.01)
        finally:
            codes = self.stop()
        return self._result(codes, t0, wall0, duration, steps)

    def _wait_for_start(self, startup_timeout):
        # Return t0, the time base of the trace (see below).
        recorder, executor = self.recorder, self.executor
        deadline = time.monotonic() + startup_timeout
        if self.bag is not None or self.in_process_bag is not None:
            # The bag must hold the run from its first step: wait for the recorder.
            while not recorder_subscribed(recorder.node):
                executor.spin_once(timeout_sec=0.05)
                if self.bag is not None and self.bag.poll() is not None:
                    raise BringupError(f'the recorder exited (code {self.bag.returncode})')
                if time.monotonic() > deadline:
                    raise BringupError('the recorder did not subscribe to the topics')
        if self.lockstep:
            # Subscribe before the first step: state and truth are volatile topics.
            while not (recorder.ready() and recorder.start_client.service_is_ready()):
                executor.spin_once(timeout_sec=0.05)
                if time.monotonic() > deadline:
                    raise BringupError('the nodes did not come up for lockstep')
            recorder.start_client.call_async(recorder.Trigger.Request())
        # Real time: the scenario's clock starts when the loop controls (every node up and
        # every sensor fresh), so no step of the profile falls into the start-up.
        while (recorder.first_state is None if self.lockstep else
               (recorder.first_active is None or recorder.truths.count == 0)):
            executor.spin_once(timeout_sec=0.05)
            self._check_alive(' during startup')
            if time.monotonic() > deadline:
                raise BringupError(f'no active controller state within {startup_timeout} s')
        if self.lockstep:
            return recorder.first_state[0]
        # The scenario's clock starts now, and the trace's time base must be the same instant
        # on the controller's clock (its ~/state stamps are node time, the system clock in
        # real time, as this node's). The first active state's stamp is not that: DDS
        # discovery can deliver the first truth a second after it (measured 1.09 and 1.16 s),
        # and every profile edge then lay that much after its plateau's start.
        return recorder.clock_now()

    def _drive_lockstep(self, duration, steps, wall0, progress):
        # The plant steps the graph; this waits until every step's state and truth are in.
        recorder = self.recorder
        while True:
            self.executor.spin_once(timeout_sec=0.01)
            if recorder.states.count >= steps and recorder.truths.count > steps:
                return
            if time.monotonic() - wall0 > max(60.0, duration * 2.0):
                raise BringupError('lockstep run stalled')
            if progress is not None:
                progress(recorder)
            self._check_alive()

    def _drive_real_time(self, duration, target, t0, wall0, progress):
        # This node publishes the target profile on the trace's clock (t = node time - t0).
        recorder, scenario = self.recorder, self.scenario
        last_pub, last_value = -math.inf, None
        while True:
            self.executor.spin_once(timeout_sec=0.01)
            now_wall = time.monotonic()
            if now_wall - wall0 >= duration:
                return
            elapsed = recorder.clock_now() - t0
            value = scenario.target(elapsed) if scenario is not None else target
            # A new level goes out at once (an edge is not held back to the next 20 ms
            # repetition); the repetitions cover a lost sample and a late subscriber.
            if value is not None and (value != last_value or now_wall - last_pub >= 0.02):
                recorder.publish_target(value)
                last_pub, last_value = now_wall, value
            if progress is not None:
                progress(recorder)
            self._check_alive()

    def _result(self, codes, t0, wall0, duration, steps):
        recorder, scenario = self.recorder, self.scenario
        trace = build_trace(recorder.states.rows(), recorder.truths.rows(), self.period,
                            self.lockstep, t0, directory=self.directory)
        metrics = None
        if scenario is not None:
            if self.lockstep:
                trace = first_steps(trace, steps)
            from hydro_force_control.study.metrics import evaluate
            try:
                metrics = evaluate(trace, scenario)
            except ValueError as e:     # e.g. a run too short for a plateau's steady window
                metrics = {'error': f'metrics not computed: {e}'}
        # An interrupted run has no expected message count.
        check_bag = self.record is not None and self.lockstep and not self.interrupted
        return RunResult(trace=trace, metrics=metrics, exit_codes=codes,
                         wall_time=time.monotonic() - wall0, interrupted=self.interrupted,
                         malformed=recorder.malformed,
                         bag_missing=_bag_missing(self.record, steps) if check_bag else {})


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
