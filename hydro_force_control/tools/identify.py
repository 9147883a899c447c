"""
Identify the actuator from a bag of an identification run and write a tuned controller.

Usage: ``identify BAG --out DIR`` (``ros2 run hydro_force_control identify BAG --out DIR``).
BAG is a rosbag2 recording of the controller running the identification algorithm
(``algorithm: identify``, ``config/scenarios/identify.yaml``): the controller's
``/controller/state`` (or the sensor topics ``/head_pressure``, ``/rod_pressure``,
``/joint_states`` and ``/valve_command``), with the controller's parameters as ``bag record``
stores them, and ``/valve_command_delayed`` or ``/deadtime_relay/measured_delay`` to split off
the software deadtime where a relay ran. DIR (new or empty) gets:

- ``controller.yaml``: a ROS params file (``controller: ros__parameters:``) with the identified
  ``estimated_deadtime``, ``estimated_stiffness``, ``estimated_mass``, the valve openings and
  flow-gain shape (``actuator.*``) and the recommended ``proxy_viscosity``, the stabilizer on
  and ``algorithm: paper``; loadable as it is by ``controller --ros-args --params-file`` and
  ``bag replay --params``;
- ``report.md`` with every estimate, its standard error and the fit residuals, the ``tune``
  recommendation, and the plots ``run.png``, ``flow.png``, ``pulses.png``, ``contact.png``.

A bag that lacks the topics or the excitation gets one line saying what is missing and how to
record it (exit code 2).
"""

import argparse
import math
import os
from pathlib import Path
import shutil
import sys
import tempfile

from hydro_force_control.bag import BagError
from hydro_force_control.ros.interfaces import COMMAND_TOPIC, DELAYED_COMMAND_TOPIC, STATE_TOPIC
from hydro_force_control.study.identify import IdentificationError

SENSORS = ('/head_pressure', '/rod_pressure', '/joint_states', COMMAND_TOPIC)
RELAY_DELAY_TOPIC = '/deadtime_relay/measured_delay'
RECORD_HINT = ('record the identification run with all package topics (bringup --scenario '
               'config/scenarios/identify.yaml --record DIR, or ros2 bag record -s mcap '
               '/controller/state /head_pressure /rod_pressure /joint_states /valve_command '
               '/valve_command_delayed)')


class _Parser(argparse.ArgumentParser):
    """ArgumentParser that reports errors as one line and exit code 2 (no usage dump)."""

    def error(self, message):
        self.exit(2, f'{self.prog}: error: {message}\n')


def _parser():
    p = _Parser(prog='identify', description=__doc__.splitlines()[1])
    p.add_argument('bag', help='rosbag2 directory of an identification run')
    p.add_argument('--out', required=True, help='output directory (new or empty)')
    p.add_argument('--params', nargs='+', default=[], metavar='YAML',
                   help="the run's controller params files, applied over the recorded "
                   "parameters (ros2 bag record stores none; 'bag record' does)")
    p.add_argument('--no-plots', action='store_true', help='write report.md without the plots')
    return p


def _config(rec, params_files=()):
    """Return the run's ReplayConfig, its parameter values and a note on their source."""
    from hydro_force_control.bag.replay import replay_config
    from hydro_force_control.bag.storage import load_params_files
    values = dict(rec.parameters)
    if params_files:
        values.update(load_params_files(params_files))
    algorithm = values.get('algorithm')
    if algorithm is not None and algorithm != 'identify':
        raise IdentificationError(
            f'the bag records a run of algorithm {algorithm!r}, not an identification run: '
            "record one with algorithm 'identify' (config/scenarios/identify.yaml)")
    note = '' if values else ('the bag carries no controller parameters: the package '
                              "defaults are assumed (record with 'bag record', which stores "
                              "them, or give the run's params file with --params)")
    return replay_config(values), values, note


def _software_deadtime(rec, lockstep, period):
    """Return the relay's delay (s) the bag shows, or NaN."""
    import numpy as np
    if rec.has(RELAY_DELAY_TOPIC):
        return float(np.median(rec.series[RELAY_DELAY_TOPIC].values[:, 0]))
    if lockstep and rec.has(COMMAND_TOPIC) and rec.has(DELAYED_COMMAND_TOPIC):
        from hydro_force_control.study.identify import sequence_lag
        lag = sequence_lag(rec.series[COMMAND_TOPIC].values[:, 0],
                           rec.series[DELAYED_COMMAND_TOPIC].values[:, 0])
        return lag * period if lag is not None else math.nan
    return math.nan


def run_data(bag, params_files=()):
    """Return ``(RunData, the run's parameter values, notes)`` of the bag at ``bag``."""
    import numpy as np
    from hydro_force_control.bag.recording import Recording
    from hydro_force_control.sensing import absolute_to_gauge, force_from_pressures
    from hydro_force_control.study.identify import RunData
    rec = Recording(bag)
    config, values, note = _config(rec, params_files)
    notes = [note] if note else []
    options = dict(config.options)
    lockstep = bool(values.get('lockstep', False))
    if rec.has(STATE_TOPIC):
        st = rec.state()
        if np.all(np.isnan(st['position'])):
            raise BagError(f'{STATE_TOPIC} of {str(bag)!r} has no position column (a bag of an '
                           f'older version): {RECORD_HINT}')
        t, u, f, pos = st['t'], st['u'], st['f'], st['position']
        active = st['active'] == 1.0
        source = STATE_TOPIC
    else:
        missing = [s for s in SENSORS if not rec.has(s)]
        if missing:
            raise BagError(f'bag {str(bag)!r} has no messages on {", ".join(missing)} (and no '
                           f'{STATE_TOPIC}): {RECORD_HINT}')
        # One sample per valve command (one per controller cycle), the latest sensor samples
        # received before it, on the recorder's clock.
        cmd = rec.series[COMMAND_TOPIC]
        t_ns = cmd.t_ns

        def latest(topic, column=0):
            s = rec.series[topic]
            i = np.searchsorted(s.t_ns, t_ns, side='right') - 1
            out = s.values[np.maximum(i, 0), column].astype(float)
            out[i < 0] = np.nan
            return out

        p_h = absolute_to_gauge(latest('/head_pressure'))
        p_r = absolute_to_gauge(latest('/rod_pressure'))
        f = np.array([force_from_pressures(a, b, config.actuator) for a, b in zip(p_h, p_r)])
        pos = latest('/joint_states')
        u = cmd.values[:, 0].astype(float)
        t = (t_ns - t_ns[0]) * 1e-9
        active = np.isfinite(f) & np.isfinite(pos)
        f, pos = np.nan_to_num(f), np.nan_to_num(pos)
        source = 'sensor topics and ' + COMMAND_TOPIC
    data = RunData(t=np.asarray(t, float), u=np.asarray(u, float), f=np.asarray(f, float),
                   position=np.asarray(pos, float), active=np.asarray(active, bool),
                   actuator=config.actuator, controller=config.controller, options=options,
                   software_deadtime=_software_deadtime(rec, lockstep,
                                                        config.controller.period),
                   source=f'{Path(bag).name} ({source})')
    return data, values, notes


def identify_bag(bag, out, plots=True, params_files=()):
    """Run ``identify``: write ``controller.yaml`` and ``report.md`` into ``out``."""
    from hydro_force_control.bag.replay import replay_config
    from hydro_force_control.bag.storage import check_output_dir
    from hydro_force_control.study import identify as ident_mod
    check_output_dir(out)
    data, recorded, notes = run_data(bag, params_files)
    result = ident_mod.identify(data)
    values = ident_mod.controller_values(result, recorded)
    replay_config(values)      # the file must load as the node loads it: refuse it here if not
    out = Path(out).absolute()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f'.{out.name}.partial.', dir=out.parent))
    try:
        header = (f'# Identified from {Path(bag).name} by identify (hydro_force_control); '
                  'report.md says how.\n# ros2 run hydro_force_control controller --ros-args '
                  '--params-file controller.yaml\n')
        (tmp / 'controller.yaml').write_text(header + ident_mod.params_file_text(values))
        images = ident_mod.plot_identification(result, data, tmp) if plots else []
        (tmp / 'report.md').write_text(ident_mod.report_markdown(
            result, data, images, notes=notes))
        if out.is_dir():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return result


def main(argv=None):
    """Run ``identify``; return the exit code (0, or 2 with one line on bad input)."""
    argv = sys.argv[1:] if argv is None else argv
    if '--ros-args' in argv:        # ros2 run passes them; they are not ours
        argv = argv[:argv.index('--ros-args')]
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:
        return exc.code
    try:
        result = identify_bag(args.bag, args.out, plots=not args.no_plots,
                              params_files=args.params)
    except (BagError, IdentificationError) as e:
        print(f'identify: error: {" ".join(str(e).split())}', file=sys.stderr)
        return 2
    except OSError as e:
        print(f'identify: error: {e.strerror or e}: {e.filename or ""}'.rstrip(': '),
              file=sys.stderr)
        return 2
    c = result.controller
    print(f'{args.out}/controller.yaml: T^_d = {c.estimated_deadtime:.3f} s, '
          f'K^_r = {c.estimated_stiffness:.4g} N/m, M^ = {c.estimated_mass:.3g} kg, '
          f'B_x = {c.proxy_viscosity:.4g} N s/m, flow gain {result.actuator.flow_gain:.3g}; '
          f'{args.out}/report.md')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
