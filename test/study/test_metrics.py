"""Metrics on synthetic traces whose answers are known in closed form."""

import dataclasses
import math

from hydro_force_control.sim.plant import PlantParams
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.sim.simulation import simulate, Trace, TRACE_FIELDS
from hydro_force_control.study.metrics import (chirp_cycles, contact_losses, dominant_frequency,
                                               evaluate, onset_delays, plateau_metrics,
                                               step_responses)
from hydro_force_control.target import TargetProfile
import numpy as np
import pytest

T = 0.01


def make_trace(t, f, f_d, **extra):
    n = len(t)
    arrays = {name: np.zeros(n) for name in TRACE_FIELDS}
    arrays.update(t=t, f=np.asarray(f, float), f_d=np.asarray(f_d, float))
    arrays['in_contact'] = np.ones(n, bool)
    arrays['at_relief'] = np.zeros(n, bool)
    arrays['active'] = np.ones(n, bool)
    arrays['limited'] = np.zeros(n, np.int8)
    for key, value in extra.items():
        arrays[key] = np.asarray(value)
    return Trace(**arrays)


def step_scenario(levels=(200.0, 700.0), times=(2.0, 7.0), duration=12.0, **kw):
    return Scenario(target=TargetProfile.steps(levels, times), start_time=times[0],
                    duration=duration, **kw)


def test_first_order_step_settling_time_is_tau_ln_20():
    # Band for a 500 N step: max(5 % of 500, 10) = 25 N; exp(-t/tau) 500 = 25 at tau ln 20.
    s = step_scenario()
    t = np.arange(200, 1200) * T
    tau = 0.2
    f = np.where(t < 7.0, 200.0, 700.0 - 500.0 * np.exp(-(t - 7.0) / tau))
    f_d = np.where(t < 7.0, 200.0, 700.0)
    plateaus = plateau_metrics(make_trace(t, f, f_d), s)
    assert len(plateaus) == 2
    second = plateaus[1]
    assert second.step == 500.0 and second.target == 700.0
    assert second.settling_time == pytest.approx(tau * math.log(20.0), abs=T)
    assert second.overshoot_pct == 0.0
    # In the steady window (10-12 s) the error is at most 500 exp(-15) = 1.5e-4 N.
    assert second.steady_rms < 1.6e-4 and abs(second.steady_bias) < 1.6e-4


def test_overshoot_bias_rms_and_oscillation():
    s = step_scenario()
    t = np.arange(200, 1200) * T
    f_d = np.where(t < 7.0, 200.0, 700.0)
    bump = 100.0 * np.exp(-((t - 7.5) / 0.05) ** 2)            # peak 100 N over a 500 N step
    ripple = 30.0 * np.sin(2.0 * math.pi * 3.0 * t)
    f = np.where(t < 7.0, 190.0, 700.0 + bump + np.where(t > 9.0, ripple, 0.0))
    p1, p2 = plateau_metrics(make_trace(t, f, f_d), s)
    assert p1.steady_bias == pytest.approx(-10.0) and p1.steady_rms == pytest.approx(10.0)
    assert p2.overshoot_pct == pytest.approx(20.0, abs=0.1)
    assert p2.steady_rms == pytest.approx(30.0 / math.sqrt(2.0), rel=0.02)
    assert p2.oscillation == pytest.approx(30.0, rel=0.01)
    assert p2.frequency == pytest.approx(3.0, abs=0.1)
    assert math.isnan(p2.settling_time)          # a 30 N ripple never stays in the 25 N band


def test_passing_through_the_band_is_not_settling():
    s = step_scenario(levels=(700.0,), times=(2.0,), duration=7.0)
    t = np.arange(200, 700) * T
    f = 700.0 + 100.0 * np.cos(2.0 * math.pi * 0.7 * (t - 2.0))
    (p,) = plateau_metrics(make_trace(t, f, np.full_like(t, 700.0)), s)
    assert math.isnan(p.settling_time)


def test_dominant_frequency_of_a_sine_and_of_a_flat_signal():
    t = np.arange(0, 200) * T
    assert dominant_frequency(t, np.sin(2 * math.pi * 6.25 * t)) == pytest.approx(6.25, abs=0.05)
    assert math.isnan(dominant_frequency(t, np.full_like(t, 3.0)))
    assert math.isnan(dominant_frequency(t, np.sin(2 * math.pi * 0.3 * t)))   # < 1.5 cycles


def test_contact_losses_count_departures_after_first_contact():
    s = step_scenario()
    contact = np.array([0, 0, 1, 1, 0, 0, 1, 0, 1, 1], bool)
    t = np.arange(len(contact)) * T
    tr = make_trace(t, np.zeros(len(t)), np.zeros(len(t)), in_contact=contact)
    assert contact_losses(tr, s) == 2


def test_chirp_gain_and_phase_from_least_squares_fit():
    s = Scenario(target=TargetProfile.chirp(500.0, 300.0, 4.0, 2.0, 1.0, 1.0), start_time=0.0,
                 duration=12.0)
    t = np.arange(0, 1200) * T
    f_d = np.array([s.target(x) for x in t])
    lag = math.radians(30.0)
    f = np.full_like(t, 500.0)
    for start, period in zip(s.target.cycle_starts, s.target.cycle_periods):
        m = (t >= start) & (t < start + period)
        f[m] = 480.0 + 150.0 * np.sin(2.0 * math.pi * (t[m] - start) / period - lag)
    cycles = chirp_cycles(make_trace(t, f, f_d), s)
    assert [c['frequency'] for c in cycles] == pytest.approx([0.25, 1 / 3, 0.5])
    for c in cycles:
        assert c['gain'] == pytest.approx(0.5, abs=1e-6)
        assert c['phase_deg'] == pytest.approx(-30.0, abs=1e-4)


def test_onset_delay_reads_the_encoder_after_each_command_step():
    s = Scenario(command=TargetProfile.steps([0.0, 1.0], [0.0, 0.2]), start_time=0.0,
                 duration=0.5, plant=PlantParams.preset('paper_lab', environment='free'))
    t = np.arange(0, 50) * T
    u = np.where(t >= 0.2 - 1e-9, 1.0, 0.0)
    position = np.where(t >= 0.25 - 1e-9, 0.1 + (t - 0.24) * 0.1, 0.1)   # moves from 0.25 s on
    tr = make_trace(t, np.zeros(50), np.zeros(50), u_cmd=u, position=position)
    assert onset_delays(tr, s) == pytest.approx([0.05], abs=1e-9)
    assert evaluate(tr, s)['onset_delay_max'] == pytest.approx(0.05, abs=1e-9)


def test_evaluate_summarises_plateaus_and_run_fractions():
    s = step_scenario()
    t = np.arange(200, 1200) * T
    f_d = np.where(t < 7.0, 200.0, 700.0)
    limited = (np.arange(len(t)) % 4 == 0).astype(np.int8)
    relief = np.arange(len(t)) < 100
    velocity = np.where(t < 3.0, 0.02, -0.001)
    m = evaluate(make_trace(t, f_d.copy(), f_d, limited=limited, at_relief=relief,
                            velocity=velocity), s)
    assert m['stabilizer_active_fraction'] == pytest.approx(0.25)
    assert m['relief_fraction'] == pytest.approx(0.1)
    assert m['max_abs_velocity'] == pytest.approx(0.02)
    assert m['steady_rms_max'] == 0.0 and m['settling_time_max'] == 0.0
    assert len(m['plateaus']) == 2


def test_target_changes_after_the_end_of_a_shortened_run_make_no_plateau():
    s = step_scenario(levels=(200.0, 700.0, 200.0), times=(2.0, 7.0, 12.0), duration=4.0)
    t = np.arange(200, 400) * T
    m = evaluate(make_trace(t, np.full_like(t, 200.0), np.full_like(t, 200.0)), s)
    assert len(m['plateaus']) == 1 and m['plateaus'][0]['end'] == pytest.approx(4.0)
    assert m['steady_rms_max'] == 0.0


def test_a_target_step_received_late_still_counts_as_a_plateau():
    # Over DDS the controller sees the step 20-40 ms after the profile's edge (issue: bringup
    # reported no overshoot or settling in 4 of 6 runs).
    scenario = Scenario(start_time=0.5, duration=6.0,
                        target=TargetProfile.steps([0.0, 200.0, 700.0], [0.0, 0.5, 3.0]))
    trace = simulate(scenario)
    on_time = plateau_metrics(trace, scenario)
    late = np.array(trace.f_d)
    for edge in (0.5, 3.0):
        lag = (trace.t >= edge - 1e-9) & (trace.t < edge + 0.03)
        late[lag] = late[np.argmax(lag) - 1]
    delayed = plateau_metrics(dataclasses.replace(trace, f_d=late), scenario)
    assert [p.target for p in delayed] == [p.target for p in on_time] == [200.0, 700.0]
    assert [p.overshoot_pct for p in delayed] == [p.overshoot_pct for p in on_time]


def test_step_responses_read_delay_reach_swing_and_crossings():
    # A 500 N step at 7 s with 0.3 s software deadtime: the force holds for 0.3 s, then rises
    # to the target at 8 s and oscillates about it, 40 N at 2 Hz, decaying not at all.
    s = step_scenario(deadtime=0.3)
    t = np.arange(200, 1200) * T
    f_d = np.where(t < 7.0, 200.0, 700.0)
    rise = np.clip((t - 7.3) / 0.7, 0.0, 1.0)
    f = np.where(t < 7.0, 200.0, 200.0 + 500.0 * rise
                 + np.where(t >= 8.0, 40.0 * np.sin(2.0 * math.pi * 2.0 * (t - 8.0)), 0.0))
    first, second = step_responses(make_trace(t, f, f_d), s)
    assert first.flips == 0 and first.reach_time == 0.0 and first.swing_rms == 0.0
    assert second.step == 500.0
    assert second.reach_time == pytest.approx(1.0, abs=T)
    assert second.swing_rms == pytest.approx(40.0 / math.sqrt(2.0), rel=0.02)
    # Beyond the 25 N band on alternating sides: 2 flips per cycle over 4 s at 2 Hz.
    assert second.flips == pytest.approx(16, abs=1)
    assert second.flip_frequency == pytest.approx(2.0, rel=0.05)
    # Error once a response is possible (from 7.3 s): the ramp and the ripple.
    late = (t >= 7.3 - 1e-9) & (t < 12.0 - 1e-9)
    expected = math.sqrt(np.mean((f[late] - 700.0) ** 2))
    assert second.error_rms == pytest.approx(expected, rel=1e-9)


def test_a_creep_that_never_reaches_the_target_has_no_swing_and_no_flips():
    s = step_scenario()
    t = np.arange(200, 1200) * T
    f_d = np.where(t < 7.0, 200.0, 700.0)
    f = np.where(t < 7.0, 200.0, 700.0 - 300.0 * np.exp(-(t - 7.0) / 10.0))   # slow creep
    _, second = step_responses(make_trace(t, f, f_d), s)
    assert math.isnan(second.reach_time) and second.swing_rms == 0.0
    assert second.flips == 0 and math.isnan(second.flip_frequency)
    # One overshoot beyond the band and back inside is a single flip, not an oscillation.
    f2 = np.where(t < 7.0, 200.0, 700.0 + 100.0 * np.exp(-((t - 8.0) / 0.2) ** 2)
                  - 500.0 * np.exp(-(t - 7.0) / 0.1))
    _, overshoot = step_responses(make_trace(t, f2, f_d), s)
    assert overshoot.flips == 1 and math.isnan(overshoot.flip_frequency)


# A real-time trace (bringup over DDS) next to a simulated one: its samples come at the
# controller's jittered cycle times, some twice under one stamp or lost, and each target step
# reaches f_d tens of ms after the profile's edge (hundreds on a loaded machine). Issue 11: the
# bringup run then lacked the plateau metrics, or reported a frequency off by the jitter.
LATE = 0.3      # s: beyond the 0.25 s the plateaus once tolerated


def _late_runs():
    # The same loop run on a profile whose edges come LATE s after those of the scenario the
    # metrics are asked for: the trace of a controller that received every step late.
    # E3 at 0.3 s (stabilizer on) with 5 s plateaus.
    levels, times = [0.0, 200.0, 700.0, 200.0], np.array([0.0, 1.0, 6.0, 11.0])
    on_time = Scenario(start_time=1.0, duration=16.0, deadtime=0.3,
                       target=TargetProfile.steps(levels, times))
    late = dataclasses.replace(on_time, start_time=1.0 + LATE, target=TargetProfile.steps(
        levels, np.r_[0.0, times[1:] + LATE]))
    return on_time, late, simulate(late)


def _jittered(trace, seed=11):
    # Resample at cycle times that jitter 2-18 ms apart (mean 10 ms), drop 100 ms of samples,
    # repeat some stamps, and deliver two samples out of order.
    rng = np.random.default_rng(seed)
    t = np.cumsum(np.r_[trace.t[0], 0.004, rng.uniform(0.002, 0.018, 2 * len(trace))])
    t = t[(t <= trace.t[-1]) & ~((t > 5.0) & (t < 5.1))]
    index = np.minimum(np.searchsorted(trace.t, t, side='right') - 1, len(trace) - 1)
    arrays = {}
    for name in TRACE_FIELDS:
        value = np.asarray(getattr(trace, name))
        arrays[name] = (np.interp(t, trace.t, value) if value.dtype == float and name != 'f_d'
                        else value[index])
    arrays['t'] = t
    order = np.arange(len(t))
    order = np.r_[order[:300], order[300:400:7], order[300:]]   # 15 stamps twice
    order[[500, 501]] = order[[501, 500]]
    return Trace(**{k: v[order] for k, v in arrays.items()})


def test_late_target_steps_keep_every_plateau_and_report_the_lag():
    on_time, late, trace = _late_runs()
    reference = evaluate(trace, late)
    got = evaluate(trace, on_time)
    assert set(got) == set(reference)
    assert got['target_lag_max'] == pytest.approx(LATE, abs=1e-9)
    assert reference['target_lag_max'] == 0.0
    for p, q in zip(got['plateaus'], reference['plateaus']):
        assert p['target'] == q['target'] and p['target_lag'] == pytest.approx(LATE, abs=1e-9)
        # Measured from the profile's edge: the delivery delay is part of the settling time.
        assert p['settling_time'] == pytest.approx(q['settling_time'] + LATE, abs=1e-9,
                                                   nan_ok=True)
    # The steps and what the force does after them are the same run.
    assert got['overshoot_max_pct'] == pytest.approx(reference['overshoot_max_pct'], rel=0.01)


def test_a_real_time_trace_gives_the_metrics_of_its_simulated_twin():
    on_time, late, trace = _late_runs()
    reference = evaluate(trace, on_time)
    got = evaluate(_jittered(trace), on_time)
    assert set(got) == set(reference)
    assert got['target_lag_max'] == pytest.approx(LATE, abs=0.02)
    assert got['settling_time_max'] == pytest.approx(reference['settling_time_max'], abs=0.02,
                                                     nan_ok=True)
    for key in ('overshoot_max_pct', 'first_overshoot_pct'):
        assert got[key] == pytest.approx(reference[key], abs=1.0)
    for key in ('steady_rms_max', 'steady_bias_max_abs', 'oscillation_max'):
        assert got[key] == pytest.approx(reference[key], rel=0.1, abs=0.5)
    steps = [s.step for s in step_responses(_jittered(trace), on_time)]
    assert steps == pytest.approx([s.step for s in step_responses(trace, on_time)], abs=1.0)


def test_duplicated_and_unordered_stamps_do_not_change_the_metrics():
    on_time, _, trace = _late_runs()
    n = len(trace)
    order = np.r_[np.arange(n)[:400], np.arange(n)[350:400], np.arange(n)[400:]]
    order[[600, 601]] = order[[601, 600]]
    shuffled = Trace(**{f: np.asarray(getattr(trace, f))[order] for f in TRACE_FIELDS})
    assert evaluate(shuffled, on_time) == evaluate(trace, on_time)


def test_dominant_frequency_of_unevenly_spaced_samples():
    # Cycle jitter: the first two samples 4 ms apart, the rest 2-18 ms (a 10 ms mean).
    rng = np.random.default_rng(3)
    t = np.cumsum(np.r_[0.0, 0.004, rng.uniform(0.002, 0.018, 400)])
    x = 30.0 * np.sin(2.0 * math.pi * 3.0 * t)
    assert dominant_frequency(t, x) == pytest.approx(3.0, abs=0.1)


def test_an_identification_run_reports_no_tracking_metrics_against_its_unused_target():
    # The identify scenario's target is 0 N and unused: its presses to 700 N made a first
    # "overshoot" of ~1e5 % over the 0 N target.
    from hydro_force_control.resources import config_dir
    scenario = Scenario.from_yaml(config_dir() / 'scenarios' / 'identify.yaml')
    m = evaluate(simulate(scenario), scenario)
    assert m['excitation'] is True
    assert not ({'first_overshoot_pct', 'overshoot_max_pct', 'settling_time_max'} & set(m))
    assert m['plateaus'] == [] and m['chirp'] == []
    assert m['max_force'] > 100.0 and m['contact_losses'] >= 0       # run-wide keys stay
