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
  recommendation, and the plots ``run.png``, ``flow.png``, ``pulses.png``, ``contact.png``
  (:func:`report_markdown`, :func:`plot_identification`).

The fits are :mod:`hydro_force_control.identification`; this tool reads the bag into its
:class:`~hydro_force_control.identification.RunData` and writes what it found.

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
from hydro_force_control.hydraulics import QuasiStaticModel
from hydro_force_control.identification import (IdentificationError, identify, model_speed,
                                                RunData, sequence_lag)
from hydro_force_control.identified_controller import (controller_values, params_file_text,
                                                       PHASE_MARGIN_DEG)
from hydro_force_control.ros.interfaces import COMMAND_TOPIC, DELAYED_COMMAND_TOPIC, STATE_TOPIC
from hydro_force_control.text import markdown_table
import numpy as np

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
    if rec.has(RELAY_DELAY_TOPIC):
        return float(np.median(rec.series[RELAY_DELAY_TOPIC].values[:, 0]))
    if lockstep and rec.has(COMMAND_TOPIC) and rec.has(DELAYED_COMMAND_TOPIC):
        lag = sequence_lag(rec.series[COMMAND_TOPIC].values[:, 0],
                           rec.series[DELAYED_COMMAND_TOPIC].values[:, 0])
        return lag * period if lag is not None else math.nan
    return math.nan


def run_data(bag, params_files=()):
    """Return ``(RunData, the run's parameter values, notes)`` of the bag at ``bag``."""
    from hydro_force_control.bag.recording import Recording
    from hydro_force_control.sensing import absolute_to_gauge, force_from_pressures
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
    check_output_dir(out)
    data, recorded, notes = run_data(bag, params_files)
    result = identify(data)
    values = controller_values(result, recorded)
    replay_config(values)      # the file must load as the node loads it: refuse it here if not
    out = Path(out).absolute()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f'.{out.name}.partial.', dir=out.parent))
    try:
        header = (f'# Identified from {Path(bag).name} by identify (hydro_force_control); '
                  'report.md says how.\n# ros2 run hydro_force_control controller --ros-args '
                  '--params-file controller.yaml\n')
        (tmp / 'controller.yaml').write_text(header + params_file_text(values))
        images = plot_identification(result, data, tmp) if plots else []
        (tmp / 'report.md').write_text(report_markdown(
            result, data, images, notes=notes))
        if out.is_dir():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return result


# --------------------------------------------------------------------------- report
def _fmt(value, sigma, scale=1.0, digits=4):
    if not math.isfinite(value):
        return 'n/a', ''
    s = f'{value * scale:.{digits}g}'
    return s, (f'{sigma * scale:.2g}' if math.isfinite(sigma) else '')


def report_markdown(ident, data, images=(), notes=()):
    """Return ``report.md``: the estimates with their errors, residuals, tune and plots."""
    c = ident.controller
    fl = ident.flow
    rows = []

    def add(name, est, scale=1.0, unit=None, note=None):
        v, s = _fmt(est.value, est.sigma, scale)
        rows.append((name, v, s, unit if unit is not None else est.unit,
                     note if note is not None else est.note))

    add('total deadtime T_d (mean delay of the motion)', ident.deadtime)
    add('first motion after a command (two encoder steps)', ident.onset_delay)
    if math.isfinite(ident.software_deadtime):
        rows.append(('of T_d: software (relay)', f'{ident.software_deadtime:.4g}', '', 's',
                     'from the delayed command'))
        machine = ident.deadtime.value - ident.software_deadtime
        rows.append(('of T_d: the machine', f'{machine:.4g}', '', 's', 'T_d minus the relay'))
    (s_e, s_r, g), (ss_e, ss_r, ss_g) = (fl.scale_extend, fl.scale_retract, fl.flow_gain), \
        fl.sigma
    rows.append(('valve openings, extending (x a_ph, a_tr)', f'{s_e:.4g}', f'{ss_e:.2g}', '',
                 'effective / data sheet'))
    rows.append(('valve openings, retracting (x a_pr, a_th)', f'{s_r:.4g}', f'{ss_r:.2g}', '',
                 'effective / data sheet'))
    (x_e, x_r, x_g), (sx_e, sx_r, sx_g) = fl.shape_fit
    rows.append(('flow gain g at small openings (flow_gain)', f'{g:.4g}',
                 f'{ss_g:.2g}' if fl.shaped else '', '',
                 'used: the data need it' if fl.shaped else
                 f'not used: the fit with a shape gives g = {x_g:.3g} +- {sx_g:.2g}'))
    add('contact stiffness K_r', ident.stiffness)
    add('contact position p_0', ident.contact_position, 1e3, 'mm')
    add('moving mass M', ident.mass, note=('used' if ident.mass_identified else
                                           'not identifiable: the recorded value is kept')
        + f'; {ident.mass.note}')
    add('viscosity B (free space)', ident.viscosity)
    add('Coulomb friction F_c (free space)', ident.friction)
    lines = [f'# Identification of {data.source or "a recording"}', '',
             "Estimates with their standard errors (1 sigma, from the fits' residuals; the "
             "deadtime's from the spread over the pulses). How each is measured: "
             '`hydro_force_control/identification.py` and docs/identify.md.', '',
             markdown_table(('quantity', 'estimate', '+-', 'unit', 'note'), rows), '']
    lines += ['## The tuned controller (`controller.yaml`)', '',
              f'`tune --deadtime {ident.deadtime.value:.3g} --stiffness '
              f'{ident.stiffness.value:.4g} --mass {c.estimated_mass:.3g}` recommends '
              f'`proxy_viscosity` B_x = {ident.proxy_viscosity:.4g} N s/m for '
              f'{PHASE_MARGIN_DEG:g} deg of phase margin (crossover '
              f'{ident.crossover_frequency:.3g} rad/s), with `estimated_deadtime` T^_d = '
              f'{c.estimated_deadtime:.4g} s, `estimated_stiffness` K^_r = '
              f'{c.estimated_stiffness:.4g} N/m, `estimated_mass` M^ = '
              f'{c.estimated_mass:.4g} kg and the stabilizer on (eq. 36). The valve model '
              '(`actuator.*`) has the identified openings and flow gain: Theta_s then asks '
              "for the opening that really gives the proxy's velocity.", '']
    pts = list(ident.pulses)
    prow = []
    model = QuasiStaticModel(ident.actuator)
    sheet = QuasiStaticModel(ident.run_actuator)
    used = [p for p in pts if p.used]
    res = dict(zip([p.index for p in used], fl.residuals))
    for p in pts:
        if not p.used:
            prow.append((f'{p.u:+.4g}', f'{1e3 * p.onset:.1f}' if math.isfinite(p.onset)
                         else '', '', '', '', '', '', p.why))
            continue
        vm, vs = model_speed(model, p.u, p.force), model_speed(sheet, p.u, p.force)
        prow.append((f'{p.u:+.4g}', f'{1e3 * p.onset:.1f}',
                     f'{1e3 * p.delay:.1f}' if p.kind == 'pulse' else 'approach',
                     f'{p.force:.1f}', f'{1e3 * p.speed:.2f}', f'{1e3 * vm:.2f}',
                     f'{100.0 * res[p.index]:+.1f}', f'data sheet {1e3 * vs:.2f} mm/s'))
    lines += ['## Free-space pulses and the flow fit', '',
              'Each pulse from rest: first motion and delay of the steady motion after the '
              'command, mean force and steady speed over the steady window, the identified '
              "model's speed at that opening and force, and its error (the fit's residual).",
              '', markdown_table(('u', 'first motion (ms)', 'delay (ms)', 'force (N)',
                                  'speed (mm/s)', 'model (mm/s)', 'error (%)', 'note'), prow),
              '']
    rms = math.sqrt(sum(r * r for r in fl.residuals) / len(fl.residuals))
    lines += [f'Flow fit: relative speed residual RMS {100 * rms:.1f} %, largest '
              f'{100 * max(abs(r) for r in fl.residuals):.1f} %.', '']
    k, p0 = ident.stiffness.value, ident.contact_position.value
    crow = [(f'{1e3 * p.position:.4f}', f'{p.force:.1f}',
             f'{p.force - k * (p.position - p0):+.1f}',
             {1: 'press', -1: 'release', 0: ''}[p.direction]) for p in ident.points]
    lines += ['## Static contact points and the stiffness fit', '',
              markdown_table(('position (mm)', 'force (N)', 'residual (N)', 'after'), crow), '']
    if notes or ident.notes:
        lines += ['## Notes', ''] + [f'- {n}' for n in list(notes) + list(ident.notes)] + ['']
    if images:
        lines += ['## Measured and model', '']
        titles = {'run.png': 'The run: command, position and force',
                  'flow.png': 'Steady speed against opening: measured, identified model, '
                  'data sheet',
                  'pulses.png': 'Pulse responses: measured displacement and the model '
                  '(identified delay and speed)',
                  'contact.png': 'Static contact points and the fitted line'}
        for name in images:
            lines += [f'![{titles.get(name, name)}]({name})', '']
    lines += ['## Use it', '',
              '```bash',
              'ros2 run hydro_force_control controller --ros-args --params-file controller.yaml',
              'bag replay <a bag> --params controller.yaml --out replayed   # what it would do',
              '```', '']
    return '\n'.join(lines)


def plot_identification(ident, data, out_dir):
    """Write the report's plots into ``out_dir``; return their file names."""
    from hydro_force_control.plotting import pyplot
    plt = pyplot()
    out = Path(out_dir)
    names = []
    active = np.nonzero(data.active)[0]
    t0 = data.t[active[0]] if len(active) else 0.0
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax[0].plot(data.t - t0, data.u)
    ax[0].set_ylabel('u')
    ax[1].plot(data.t - t0, 1e3 * data.position)
    ax[1].set_ylabel('position (mm)')
    ax[2].plot(data.t - t0, data.f)
    ax[2].set_ylabel('force (N)')
    ax[2].set_xlabel('time since activation (s)')
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / 'run.png', dpi=90)
    plt.close(fig)
    names.append('run.png')

    used = [p for p in ident.pulses if p.used]
    model = QuasiStaticModel(ident.actuator)
    sheet = QuasiStaticModel(ident.run_actuator)
    fig, ax = plt.subplots(figsize=(7, 5))
    top = max(abs(p.u) for p in used)
    for sign in (-1.0, 1.0):
        us = sign * np.linspace(0.002, 1.2 * top, 60)
        forces = [p.force for p in used if p.u * sign > 0]
        f_mean = float(np.mean(forces)) if forces else 0.0
        label = ' (f = {:.0f} N)'.format(f_mean)
        ax.plot(us, [1e3 * model_speed(model, u, f_mean) for u in us], 'C0',
                label='identified model' + label if sign > 0 else None)
        ax.plot(us, [1e3 * model_speed(sheet, u, f_mean) for u in us], 'C1--',
                label='data-sheet model' + label if sign > 0 else None)
    ax.plot([p.u for p in used], [1e3 * p.speed for p in used], 'ko', label='measured')
    ax.set_xlabel('u')
    ax.set_ylabel('steady speed (mm/s)')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize='small')
    fig.tight_layout()
    fig.savefig(out / 'flow.png', dpi=90)
    plt.close(fig)
    names.append('flow.png')

    fig, ax = plt.subplots(figsize=(8, 5))
    T = data.period
    for i, p in enumerate(u for u in used if u.kind == 'pulse'):
        lo, hi = p.index, min(p.window[1] + int(round(0.1 / T)), len(data.t))
        tt = data.t[lo:hi] - data.t[lo]
        d = 1e3 * (data.position[lo:hi] - data.position[lo])
        line, = ax.plot(tt, d, '.', ms=3)
        vm = model_speed(model, p.u, p.force)
        m = 1e3 * vm * np.clip(tt - ident.deadtime.value, 0.0, p.samples * T)
        ax.plot(tt, m, '-', color=line.get_color(), lw=0.8)
    ax.set_xlabel('time since the command step (s)')
    ax.set_ylabel('displacement (mm)')
    ax.set_title('dots: measured; lines: identified model (speed after T_d)')
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / 'pulses.png', dpi=90)
    plt.close(fig)
    names.append('pulses.png')

    fig, ax = plt.subplots(figsize=(7, 5))
    ps = np.array([p.position for p in ident.points])
    fs = np.array([p.force for p in ident.points])
    k, p0 = ident.stiffness.value, ident.contact_position.value
    ax.plot(1e3 * ps, fs, 'ko', label='static points')
    xs = np.linspace(min(ps.min(), p0), ps.max(), 20)
    ax.plot(1e3 * xs, k * (xs - p0), 'C0', label=f'K_r = {k:.4g} N/m')
    ax.set_xlabel('position (mm)')
    ax.set_ylabel('force (N)')
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / 'contact.png', dpi=90)
    plt.close(fig)
    names.append('contact.png')
    return names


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
