"""
bringup streams the controller state and plant truth to disk and builds the trace from the files.

The recorder keeps no message in memory (a bounded write buffer per topic); the trace built from
the files in chunks equals a per-row reference matching (the algorithm bringup used on its
in-memory lists), in lockstep and in real time, across chunk boundaries; and a real run's trace
is still readable after bringup has removed its temporary directory (``--trace-out``).
"""

import json
import math
import os
import subprocess
import sys

from hydro_force_control.control_loop import STATE_FIELDS
from hydro_force_control.ros.interfaces import TRUTH_FIELDS
from hydro_force_control.sim.simulation import Trace, TRACE_FIELDS
from hydro_force_control.tools import bringup_recording
import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

SI = {n: i for i, n in enumerate(STATE_FIELDS)}
TI = {n: i for i, n in enumerate(TRUTH_FIELDS)}


def reference_trace(states, truths, period, lockstep, t0=0.0):
    """Match ``(seq, fields)`` rows one by one, as bringup did on its lists; return columns."""
    by_step = {}
    if lockstep:
        for _, row in truths:
            by_step[int(round(row[TI['t']] / period))] = row
    rows = []
    j = -1
    for seq, s in states:
        if lockstep:
            k = int(round(s[SI['t']] / period))
            tr, nxt = by_step.get(k), by_step.get(k + 1)
            if tr is None:
                continue
            u_applied = nxt[TI['u_applied']] if nxt is not None else math.nan
            t = s[SI['t']]
        else:
            while j + 1 < len(truths) and truths[j + 1][0] < seq:
                j += 1
            if j < 0:
                continue
            tr = truths[j][1]
            u_applied = tr[TI['u_applied']]
            t = s[SI['t']] - t0
        rows.append({
            't': t, 'f_d': s[SI['f_d']], 'f': s[SI['f']], 'v_est': s[SI['v']],
            'u_cmd': s[SI['u']], 'u_applied': u_applied, 'v_x_raw': s[SI['v_x_raw']],
            'v_x': s[SI['v_x']], 'V_RE': s[SI['V_RE']], 'V_D': s[SI['V_D']],
            'limited': s[SI['limited']], 'p_h': tr[TI['head_pressure']],
            'p_r': tr[TI['rod_pressure']], 'position': tr[TI['position']],
            'velocity': tr[TI['velocity']], 'hydraulic_force': tr[TI['hydraulic_force']],
            'contact_force': tr[TI['contact_force']], 'in_contact': tr[TI['in_contact']],
            'at_relief': tr[TI['at_relief']], 'active': s[SI['active']],
            'stiffness_estimate': s[SI['stiffness_estimate']],
            'deadtime_estimate': s[SI['deadtime_estimate']]})
    return {n: np.array([r[n] for r in rows], dtype=float) for n in TRACE_FIELDS}


def recorded_run(rng, lockstep, steps=500, period=0.01):
    """Return interleaved (seq, fields) state and truth rows of a made-up run with gaps."""
    states, truths, seq = [], [], 0
    for k in range(steps + 1):
        if rng.random() < 0.95:     # a truth lost now and then; a few sent twice
            for _ in range(2 if rng.random() < 0.03 else 1):
                seq += 1
                row = rng.normal(size=len(TRUTH_FIELDS))
                row[TI['t']] = k * period + (0.0 if lockstep else rng.normal(0, 1e-3))
                row[TI['in_contact']] = row[TI['at_relief']] = float(rng.random() < 0.5)
                truths.append((seq, row))
        if k < steps and rng.random() < 0.97:
            seq += 1
            row = rng.normal(size=len(STATE_FIELDS))
            row[SI['t']] = k * period + 1.5
            row[SI['limited']] = float(rng.integers(-1, 2))
            row[SI['active']] = float(rng.random() < 0.9)
            states.append((seq, row))
    if lockstep:    # the controller's t is the plant clock's
        for _, row in states:
            row[SI['t']] -= 1.5
    return states, truths


def write_rows(rows, path, width):
    """Record ``rows`` through a RowFile; return it."""
    out = bringup_recording.RowFile(path, width)
    for seq, data in rows:
        out.append((float(seq), *data))
    out.close()
    return out


@pytest.mark.parametrize('lockstep', [True, False], ids=['lockstep', 'real-time'])
def test_trace_from_the_files_equals_the_per_row_matching(tmp_path, monkeypatch, lockstep):
    rng = np.random.default_rng(7)
    states, truths = recorded_run(rng, lockstep)
    monkeypatch.setattr(bringup_recording.RowFile, 'ROWS_PER_WRITE', 37)
    monkeypatch.setattr(bringup_recording, 'TRACE_CHUNK', 64)  # several chunks, uneven last one
    s = write_rows(states, tmp_path / 'state.f64', 1 + len(STATE_FIELDS))
    t = write_rows(truths, tmp_path / 'truth.f64', 1 + len(TRUTH_FIELDS))
    t0 = states[0][1][SI['t']]
    trace = bringup_recording.build_trace(s.rows(), t.rows(), 0.01, lockstep, t0,
                                          directory=tmp_path)
    expected = reference_trace(states, truths, 0.01, lockstep, t0)
    assert isinstance(trace, Trace) and 100 < len(trace) < len(states) + 1
    for name in TRACE_FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(trace, name), dtype=float),
                                      expected[name], err_msg=name)
    assert trace.in_contact.dtype == bool and trace.limited.dtype == np.int8
    assert (tmp_path / 'trace.f64').stat().st_size == len(trace) * len(TRACE_FIELDS) * 8


def test_row_file_memory_is_bounded_by_its_write_buffer(tmp_path):
    width = 1 + len(STATE_FIELDS)
    rows = bringup_recording.RowFile(tmp_path / 'state.f64', width)
    most = 0
    for i in range(3 * bringup_recording.RowFile.ROWS_PER_WRITE + 5):
        rows.append([float(i)] * width)
        most = max(most, len(rows._buffer))
    assert most <= bringup_recording.RowFile.ROWS_PER_WRITE * width
    rows.flush()
    assert (tmp_path / 'state.f64').stat().st_size == rows.count * width * 8
    back = rows.rows()
    assert back.shape == (rows.count, width) and back[-1, 0] == rows.count - 1
    rows.close()


def test_recorder_writes_each_message_to_disk_and_drops_malformed_ones(ros, tmp_path):
    recorder = bringup_recording.Recorder(ros.context, tmp_path)
    ros.add(recorder.node)
    io = ros.node('stream_io')
    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    state = io.create_publisher(Float64MultiArray, 'controller/state', reliable)
    truth = io.create_publisher(Float64MultiArray, 'plant/truth', reliable)
    assert ros.spin_until(recorder.ready, 5.0)
    n = 300
    for k in range(n):
        state.publish(Float64MultiArray(data=[k * 0.01] + [1.0] * (len(STATE_FIELDS) - 1)))
        truth.publish(Float64MultiArray(data=[k * 0.01] + [2.0] * (len(TRUTH_FIELDS) - 1)))
        if k % 50 == 0:
            ros.spin_for(0.01)
    state.publish(Float64MultiArray(data=[1.0, 2.0]))     # not the ~/state layout
    assert ros.spin_until(lambda: recorder.states.count == n and recorder.truths.count == n
                          and recorder.malformed == 1, 10.0)
    recorder.close()
    assert (tmp_path / 'state.f64').stat().st_size == n * (1 + len(STATE_FIELDS)) * 8
    rows = recorder.states.rows()
    np.testing.assert_allclose(rows[:, 1], np.arange(n) * 0.01)
    assert np.all(np.diff(rows[:, 0]) > 0)      # arrival order, shared with the truths
    assert recorder.first_state[0] == 0.0


@pytest.mark.ros
def test_trace_out_is_written_after_the_run_removed_its_files(tmp_path):
    scenario = tmp_path / 'short.yaml'
    scenario.write_text(
        'scenario:\n  deadtime: 0.0\n  start_time: 0.2\n  duration: 1.5\n'
        '  target: {steps: {levels: [0.0, 600.0], times: [0.0, 0.2]}}\n')
    out = tmp_path / 'trace.csv'
    result = subprocess.run(
        [sys.executable, '-m', 'hydro_force_control.tools.bringup', '--scenario', str(scenario),
         '--lockstep', '--trace-out', str(out)], capture_output=True, text=True, timeout=120,
        env=os.environ.copy())
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    trace = Trace.from_csv(out)
    assert len(trace) == summary['samples'] == 150
    np.testing.assert_allclose(trace.t, np.arange(150) * 0.01, atol=1e-12)
    assert trace.f[-1] == pytest.approx(summary['final_force_n'], abs=1e-9)
    assert 'malformed_messages_dropped' not in summary
