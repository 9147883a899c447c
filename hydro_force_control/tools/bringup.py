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
    bringup --scenario config/scenarios/E3.yaml --deadtime 0.3 --lockstep
    bringup --scenario config/scenarios/E3.yaml --lockstep --record run_E3   # leaves a bag

``--record DIR`` runs ``bag record`` (the package's topics, with the controller's parameters)
as one more process, waits until it has subscribed before the run starts, and stops it after
the nodes, so the bag holds the whole run.
"""

import argparse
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
from hydro_force_control.ros.parameters import dataclass_specs
import yaml


class BringupError(Exception):
    """The graph could not be started or did not run as asked."""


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
    plant = {s.name: s.default for s in dataclass_specs(scenario.plant)}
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


def start_recorder(directory, log_dir=None):
    """Start ``bag record -o directory`` (the package's topics) as a child process."""
    from hydro_force_control.bag.storage import check_output_dir
    check_output_dir(directory)
    out = open(Path(log_dir) / 'bag_record.log', 'w') if log_dir is not None else None
    proc = subprocess.Popen([sys.executable, '-m', 'hydro_force_control.tools.bag', 'record',
                             '-o', str(directory)], env=os.environ.copy(),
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


class Recorder:
    """An rclpy node that records the controller state and the plant truth (and publishes f_d)."""

    def __init__(self, context):
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64, Float64MultiArray
        self.node = Node('bringup', context=context)
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.states = []
        self.truths = []
        self._seq = 0
        self.node.create_subscription(Float64MultiArray, 'controller/state', self._on_state,
                                      reliable)
        self.node.create_subscription(Float64MultiArray, 'plant/truth', self._on_truth,
                                      reliable)
        self.pub_target = self.node.create_publisher(Float64, 'target_force',
                                                     QoSProfile(depth=1))
        self.Float64 = Float64
        from std_srvs.srv import Trigger
        self.start_client = self.node.create_client(Trigger, 'plant/start')
        self.Trigger = Trigger
        self.state_subscription, self.truth_subscription = list(self.node.subscriptions)[:2]

    def ready(self):
        """Return True when the controller state and plant truth publishers are matched."""
        return (self.state_subscription.get_publisher_count() > 0
                and self.truth_subscription.get_publisher_count() > 0)

    def _on_state(self, msg):
        self._seq += 1
        self.states.append((self._seq, time.monotonic(), list(msg.data)))

    def _on_truth(self, msg):
        self._seq += 1
        self.truths.append((self._seq, time.monotonic(), list(msg.data)))

    def publish_target(self, value):
        """Publish a target force (N)."""
        self.pub_target.publish(self.Float64(data=float(value)))


def build_trace(states, truths, period, lockstep, t0=0.0):
    """
    Return a :class:`simulation.Trace` from recorded ``~/state`` and ``~/truth`` rows.

    Lockstep: rows are matched by step index (state t = k T; the truth published with step
    k + 1 carries the command applied over [t_k, t_k+1)). Real time: each state takes the last
    truth received before it, and t is relative to ``t0`` (node-clock seconds).
    """
    import numpy as np
    from hydro_force_control.sim.simulation import Trace
    si = {n: i for i, n in enumerate(STATE_FIELDS)}
    ti = {n: i for i, n in enumerate(TRUTH_FIELDS)}
    by_step = {}
    if lockstep:
        for _, _, row in truths:
            by_step[int(round(row[ti['t']] / period))] = row
    rows = []
    j = -1
    for seq, _, s in states:
        if lockstep:
            k = int(round(s[si['t']] / period))
            tr, nxt = by_step.get(k), by_step.get(k + 1)
            if tr is None:
                continue
            u_applied = nxt[ti['u_applied']] if nxt is not None else math.nan
            t = s[si['t']]
        else:
            while j + 1 < len(truths) and truths[j + 1][0] < seq:
                j += 1
            if j < 0:
                continue
            tr = truths[j][2]
            u_applied = tr[ti['u_applied']]
            t = s[si['t']] - t0
        rows.append((t, s[si['f_d']], s[si['f']], s[si['v']], s[si['u']], u_applied,
                     s[si['v_x_raw']], s[si['v_x']], s[si['V_RE']], s[si['V_D']],
                     s[si['limited']], tr[ti['head_pressure']], tr[ti['rod_pressure']],
                     tr[ti['position']], tr[ti['velocity']], tr[ti['hydraulic_force']],
                     tr[ti['contact_force']], tr[ti['in_contact']], tr[ti['at_relief']],
                     s[si['active']], s[si['stiffness_estimate']], s[si['deadtime_estimate']]))
    names = [f.name for f in fields(Trace)]
    data = np.array(rows, dtype=float).reshape(-1, len(names))
    arrays = {n: data[:, i] for i, n in enumerate(names)}
    for n in ('in_contact', 'at_relief', 'active'):
        arrays[n] = arrays[n].astype(bool)
    arrays['limited'] = arrays['limited'].astype(np.int8)
    return Trace(**arrays)


def run(arguments, scenario=None, duration=None, target=None, lockstep=False, log_dir=None,
        startup_timeout=20.0, progress=None, record=None):
    """
    Run the graph and return ``(trace or None, metrics dict or None, exit codes)``.

    ``arguments``: launch arguments (name -> string). ``duration`` (s of sim/node time)
    defaults to the scenario's. ``target`` (N) is published once per 0.1 s when no scenario
    profile is given. ``record``: a bag directory to record the run into (exit code under
    ``bag_record``).
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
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
    tmp = tempfile.TemporaryDirectory(prefix='hfc_bringup_')
    extra = None
    if scenario is not None:
        arguments['deadtime'] = repr(float(scenario.deadtime))
        arguments.setdefault('environment', scenario.plant.environment)
        arguments['environment'] = scenario.plant.environment
        extra = scenario_params_files(scenario, tmp.name, lockstep)
    context = Context()
    rclpy.init(context=context, args=[])
    executor = SingleThreadedExecutor(context=context)
    recorder = Recorder(context)
    executor.add_node(recorder.node)
    bag = None
    if record is not None:
        try:
            bag = start_recorder(record, log_dir)
        except Exception:
            executor.remove_node(recorder.node)
            recorder.node.destroy_node()
            rclpy.try_shutdown(context=context)
            tmp.cleanup()
            raise
    procs = start_nodes(arguments, extra, log_dir)
    period = scenario.controller.period if scenario is not None else 0.01
    try:
        deadline = time.monotonic() + startup_timeout
        if bag is not None:
            # The bag must hold the run from its first step: wait for the recorder.
            while not recorder_subscribed(recorder.node):
                executor.spin_once(timeout_sec=0.05)
                if bag.poll() is not None:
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
        while not recorder.states:
            executor.spin_once(timeout_sec=0.05)
            dead = [n for n, p in procs.items() if p.poll() is not None]
            if dead:
                raise BringupError(f'node(s) exited during startup: {", ".join(dead)}')
            if time.monotonic() > deadline:
                raise BringupError(f'no controller state within {startup_timeout} s')
        t0 = recorder.states[0][2][0]
        wall0 = time.monotonic()
        steps = int(round(duration / period)) if math.isfinite(duration) else None
        last_pub = -math.inf
        while True:
            executor.spin_once(timeout_sec=0.01)
            now_wall = time.monotonic()
            if lockstep:
                if len(recorder.states) >= steps and len(recorder.truths) > steps:
                    break
                if now_wall - wall0 > max(60.0, duration * 2.0):
                    raise BringupError('lockstep run stalled')
            else:
                elapsed = now_wall - wall0
                if elapsed >= duration:
                    break
                value = (scenario.target(elapsed) if scenario is not None else target)
                if value is not None and now_wall - last_pub >= 0.02:
                    recorder.publish_target(value)
                    last_pub = now_wall
            if progress is not None:
                progress(recorder)
            dead = [n for n, p in procs.items() if p.poll() is not None]
            if dead:
                raise BringupError(f'node(s) exited: {", ".join(dead)}')
        for _ in range(20):     # the last messages in flight
            executor.spin_once(timeout_sec=0.01)
    finally:
        codes = stop_nodes(procs)
        if bag is not None:
            codes.update(stop_nodes({'bag_record': bag}))
        executor.remove_node(recorder.node)
        recorder.node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=context)
        tmp.cleanup()
    trace = build_trace(recorder.states, recorder.truths, period, lockstep, t0)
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
    return trace, metrics, codes


def _first_steps(trace, n):
    from hydro_force_control.sim.simulation import Trace
    return Trace(**{f.name: getattr(trace, f.name)[:n] for f in fields(Trace)})


def _parser():
    p = argparse.ArgumentParser(prog='bringup', description=__doc__.split('\n\n')[0])
    p.add_argument('--scenario', help='scenario or experiment YAML (its scenario: block)')
    p.add_argument('--lockstep', action='store_true',
                   help='deterministic lockstep run on the plant clock (needs --scenario)')
    p.add_argument('--duration', type=float, help='run length, s (default: from the scenario)')
    p.add_argument('--target', type=float, help='constant target force to publish, N')
    p.add_argument('--trace-out', help='write the recorded trace as CSV')
    p.add_argument('--log-dir', help='write the output of each node to <dir>/<node>.log')
    p.add_argument('--record', metavar='DIR', help='record the run into a bag (new directory)')
    for name, (default, text) in LAUNCH_ARGUMENTS.items():
        if name == 'lockstep':
            continue
        p.add_argument('--' + name.replace('_', '-'), dest=name, default=default, help=text)
    return p


def main(argv=None):
    """Run ``bringup``; return an exit code (0 when every node exited 0)."""
    args = _parser().parse_args(argv)
    scenario = None
    try:
        if args.scenario:
            from hydro_force_control.sim.scenario import Scenario
            scenario = Scenario.from_yaml(args.scenario)
            if args.deadtime:
                scenario = replace(scenario, deadtime=float(args.deadtime))
            if args.environment:
                from hydro_force_control.sim.plant import PlantParams
                scenario = replace(scenario, plant=PlantParams.preset(
                    args.preset or 'paper_lab', environment=args.environment))
        if scenario is None and args.duration is None:
            args.duration = math.inf
        arguments = {k: getattr(args, k) for k in LAUNCH_ARGUMENTS if k != 'lockstep'}
        trace, metrics, codes = run(arguments, scenario, args.duration, args.target,
                                    args.lockstep, args.log_dir, record=args.record)
    except KeyboardInterrupt:
        return 0
    except (BringupError, ValueError, OSError, BagError) as e:
        print(f'bringup: error: {e}', file=sys.stderr)
        return 2
    if args.trace_out:
        trace.to_csv(args.trace_out)
    summary = {'samples': len(trace), 'wall_time_s': round(run.wall_time, 3),
               'exit_codes': codes}
    if len(trace):
        summary['final_force_n'] = float(trace.f[-1])
        summary['final_target_n'] = float(trace.f_d[-1])
    if args.record:
        summary['bag'] = args.record
    if metrics is not None:
        summary['metrics'] = {k: v for k, v in metrics.items() if not isinstance(v, list)}
    print(json.dumps(summary, indent=2, default=str))
    return 0 if all(c == 0 for c in codes.values()) else 1


if __name__ == '__main__':
    raise SystemExit(main())
