"""The offline ``bag`` commands: replay, plot and export, with atomic outputs (no ROS import)."""

import json
import os
from pathlib import Path
import shutil
import tempfile

from hydro_force_control.bag import BagError, CommandError, plot, recording, replay, storage
from hydro_force_control.ros import interfaces
from hydro_force_control.yamlio import parse_yaml
import numpy as np

# --------------------------------------------------------------------------- offline commands


def _parse_sets(sets):
    # Values are read as rcl reads ``-p name:=value`` (YAML 1.2: ``3.0e4`` is a double).
    out = {}
    for s in sets or ():
        name, sep, text = s.partition(':=')
        if not sep or not name:
            raise CommandError(f'-p {s!r}: expected name:=value')
        try:
            out[name] = parse_yaml(text)
        except Exception:   # noqa: B902 (any YAML error is one line for the user)
            raise CommandError(f'-p {s!r}: the value is not a YAML scalar') from None
    return out


def _finish_dir(tmp, out):
    # The output appears complete or not at all: built aside, then renamed into place.
    out = Path(out)
    if out.is_dir():
        out.rmdir()
    os.replace(tmp, out)


def _tmp_beside(out):
    out = Path(out).absolute()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f'.{out.name}.partial.', dir=out.parent))
    storage.honour_umask(tmp, directory=True)     # mkdtemp makes it 0700
    return tmp


def _state_message(values, field_names):
    ts = storage.typestore()
    T = ts.types
    layout = T['std_msgs/msg/MultiArrayLayout'](dim=[T['std_msgs/msg/MultiArrayDimension'](
        label=','.join(field_names), size=len(field_names), stride=len(field_names))],
        data_offset=0)
    msg = T['std_msgs/msg/Float64MultiArray'](
        layout=layout, data=np.asarray(values, dtype=np.float64))
    return ts.serialize_cdr(msg, 'std_msgs/msg/Float64MultiArray')


def _write_replay_bag(path, bag, result):
    ts = storage.typestore()
    Float64 = ts.types['std_msgs/msg/Float64']
    writer = storage.BagWriter(path)
    try:
        qos = storage.topic_qos(bag)
        for topic, (msgtype, offered) in qos.items():
            if storage.known_type(msgtype):
                writer.add_topic(topic, msgtype, offered)
        reliable = [storage.make_qos()]
        writer.add_topic(replay.REPLAY_COMMAND_TOPIC, 'std_msgs/msg/Float64', reliable)
        writer.add_topic(replay.REPLAY_STATE_TOPIC, 'std_msgs/msg/Float64MultiArray', reliable)
        for topic, _, t, data, _ in storage.raw_messages(bag, set(writer.connections)):
            writer.write(topic, t, data)
        state_t = None
        rec = recording.Recording(bag, topics={interfaces.STATE_TOPIC})
        state = interfaces.STATE_TOPIC
        if rec.has(state) and len(rec.series[state]) == len(result):
            state_t = rec.series[interfaces.STATE_TOPIC].t_ns
        c = result.columns
        for k in range(len(result)):
            t_ns = int(state_t[k]) if state_t is not None else int(round(c['t'][k] * 1e9))
            writer.write(replay.REPLAY_COMMAND_TOPIC, t_ns,
                         ts.serialize_cdr(Float64(data=float(c['u'][k])),
                                          'std_msgs/msg/Float64'))
            writer.write(replay.REPLAY_STATE_TOPIC, t_ns, _state_message(
                [c[n][k] for n in replay.REPLAY_FIELDS], replay.REPLAY_FIELDS))
    finally:
        writer.close()


def replay_command(bag, out, params_files=(), sets=(), mode='auto'):
    """Run ``bag replay``: CSV, new bag, metrics and plot in ``out``; return the metrics."""
    storage.check_output_dir(out)
    rec = recording.Recording(bag)
    values = dict(rec.parameters)
    source = 'recorded' if values else 'package defaults (the bag carries no parameters)'
    if params_files:
        values.update(storage.load_params_files(params_files))
        source = ('recorded + ' if rec.parameters else '') + ', '.join(params_files)
    overrides = _parse_sets(sets)
    values.update(overrides)
    if overrides:
        source += ' + -p ' + ', '.join(f'{k}:={v!r}' for k, v in overrides.items())
    config = replay.replay_config(values)
    if mode == 'state' or (mode == 'auto' and rec.has(interfaces.STATE_TOPIC)):
        rec.require(interfaces.STATE_TOPIC, why='for a replay from the recorded state')
    result = replay.replay(rec, config, mode)
    metrics = replay.replay_metrics(result, config)
    metrics['parameters'] = source
    metrics['overrides'] = overrides
    tmp = _tmp_beside(out)
    try:
        result.to_csv(tmp / 'replay.csv')
        _write_replay_bag(tmp / 'bag', bag, result)
        (tmp / 'metrics.json').write_text(json.dumps(metrics, indent=2, sort_keys=True) + '\n')
        if rec.has(interfaces.STATE_TOPIC):
            trace = recording.recording_trace(rec)
            title = (f'replay of {Path(bag).name}: B_x = {config.controller.proxy_viscosity:g} '
                     f'N s/m, M_x = {config.controller.proxy_mass:g} kg')
            plot.plot_trace(trace, tmp / 'replay.png', title=title, replayed=result)
        _finish_dir(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return metrics


def _write_file_atomic(out, write):
    out = Path(out)
    if out.is_dir():
        raise BagError(f'output {str(out)!r} is a directory')
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{out.name}.', suffix=out.suffix, dir=out.parent)
    os.close(fd)
    try:
        write(tmp)
        storage.honour_umask(tmp)     # mkstemp makes it 0600
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def plot_command(bag, out):
    """Run ``bag plot``: the standard plots of a bag with the package's topics."""
    rec = recording.Recording(bag)
    rec.require(interfaces.STATE_TOPIC, why='for the plots')
    trace = recording.recording_trace(rec)
    _write_file_atomic(out, lambda p: plot.plot_trace(trace, p, title=Path(bag).name))
    return len(trace)


def export_command(bag, out):
    """Run ``bag export``: the per-cycle trace (``simulation.TRACE_FIELDS``) as CSV."""
    rec = recording.Recording(bag)
    rec.require(interfaces.STATE_TOPIC, why='for the export')
    trace = recording.recording_trace(rec)
    _write_file_atomic(out, trace.to_csv)
    return len(trace)
