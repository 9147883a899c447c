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

This module is the command line only (arguments in, summary out); the run itself is
:func:`.bringup_engine.run`, which returns a :class:`.bringup_engine.RunResult`.
"""

import argparse
from dataclasses import replace
import json
import math
import signal
import sys

from hydro_force_control.bag import BagError
from hydro_force_control.ros.nodegraph import LAUNCH_ARGUMENTS
from hydro_force_control.tools.bringup_engine import BringupError, run, Stopped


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


def scenario_of(args):
    """Return the scenario the arguments ask for (None without ``--scenario``)."""
    if not args.scenario:
        return None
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
    return scenario


def main(argv=None):
    """Run ``bringup``; return an exit code (0 when every node exited 0)."""
    args = _parser().parse_args(argv)
    for sig in STOP_SIGNALS:
        signal.signal(sig, _raise_stopped)
    try:
        scenario = scenario_of(args)
        if scenario is not None:
            c = scenario.controller
            print(f'bringup: {scenario.name}: deadtime {scenario.deadtime:g} s, T^_d '
                  f'{c.estimated_deadtime:g} s, {scenario.algorithm} (stabilizer '
                  f'{"on" if c.stabilizer_enabled else "off"}), plant '
                  f'{args.preset or "of the scenario"}, {scenario.plant.environment}, '
                  f'{args.duration if args.duration is not None else scenario.duration:g} s',
                  file=sys.stderr)
        duration = args.duration
        if scenario is None and duration is None:
            duration = math.inf
        arguments = {k: getattr(args, k) for k in LAUNCH_ARGUMENTS if k != 'lockstep'}
        result = run(arguments, scenario, duration, args.target, args.lockstep, args.log_dir,
                     record=args.record, single_process=args.single_process)
    except KeyboardInterrupt as e:
        # Before the run (start-up) or after it (the trace): no summary to print.
        print(f'bringup: stopped by {getattr(e, "signal", "SIGINT")}; every node was stopped, '
              'no summary', file=sys.stderr)
        return 0
    except (BringupError, ValueError, OSError, BagError) as e:
        print(f'bringup: error: {e}', file=sys.stderr)
        return 2
    if args.trace_out:
        result.trace.to_csv(args.trace_out)
    print(json.dumps(strict_json(summary(result, args.record)), indent=2, allow_nan=False))
    return 0 if result.ok else 1


def summary(result, record=None):
    """
    Return the printed summary of a :class:`.bringup_engine.RunResult` (a JSON-able dict).

    Warns on stderr about what the numbers do not cover: a stop signal, a bag that lacks
    messages (``record``: its directory), a target that reached the controller late.
    """
    trace, metrics = result.trace, result.metrics
    out = {'samples': len(trace), 'wall_time_s': round(result.wall_time, 3),
           'exit_codes': result.exit_codes}
    if result.interrupted:
        out['interrupted'] = result.interrupted
        print(f'bringup: stopped by {result.interrupted} after {result.wall_time:.1f} s of the '
              'run; every node was stopped, the summary covers what ran', file=sys.stderr)
    if result.malformed:
        out['malformed_messages_dropped'] = result.malformed
    if result.bag_missing:
        out['bag_messages_missing'] = result.bag_missing
        print(f'bringup: warning: the bag {record} lacks messages the run published '
              f'({", ".join(f"{t}: {n}" for t, n in result.bag_missing.items())}): the '
              'recorder fell behind a lockstep run faster than it can write (--single-process '
              'records in step)', file=sys.stderr)
    if len(trace):
        out['final_force_n'] = float(trace.f[-1])
        out['final_target_n'] = float(trace.f_d[-1])
    if record:
        out['bag'] = record
    lag = (metrics or {}).get('target_lag_max', 0.0)
    from hydro_force_control.study.metrics import TARGET_LAG_MAX
    if lag > TARGET_LAG_MAX:
        print(f'bringup: warning: a target step reached the controller {lag:.3f} s after its '
              f'edge (more than {TARGET_LAG_MAX:g} s): the machine is too loaded for the '
              'real-time run; its settling times include the delay', file=sys.stderr)
    if metrics is not None:
        out['metrics'] = {k: v for k, v in metrics.items() if not isinstance(v, list)}
    return out


if __name__ == '__main__':
    raise SystemExit(main())
