"""The identification run ('identify'): its phases, its guards and its safety on a plant."""

from dataclasses import replace
import math
from pathlib import Path

from hydro_force_control.algorithms import ALGORITHMS, make_controller
from hydro_force_control.controller import ControllerParams
from hydro_force_control.excitation import IdentificationExcitation, OPTIONS, PHASES
from hydro_force_control.hydraulics import QuasiStaticModel
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.sim.simulation import simulate
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
MODEL = QuasiStaticModel()
T = 0.01


def scenario(**changes):
    base = Scenario.from_yaml(ROOT / 'config' / 'scenarios' / 'identify.yaml')
    return replace(base, **changes)


@pytest.fixture(scope='module')
def run():
    """Simulate the shipped identification run on its plant (paper_lab, rubber, 0.3 s)."""
    s = scenario()
    return s, simulate(s)


def runs_of(u):
    """Return (start, length, value) of every run of one constant non-zero command."""
    out, k = [], 0
    while k < len(u):
        if u[k] != 0.0:
            j = k
            while j < len(u) and u[j] == u[k]:
                j += 1
            out.append((k, j - k, u[k]))
            k = j
        else:
            k += 1
    return out


# ---------------------------------------------------------------- on the simulated plant
def test_the_run_pulses_both_ways_then_presses_the_environment_and_releases(run):
    s, tr = run
    start = np.argmax(tr.active)
    p_start = tr.position[start]
    runs = runs_of(tr.u_cmd)
    first_contact = int(np.argmax(tr.in_contact[start:])) + start
    free = [r for r in runs if r[0] < first_contact]
    amplitudes = ALGORITHMS['identify'].cls(s.controller, MODEL,
                                            **dict(s.algorithm_options)).amplitudes
    # Every pulse opening, retracting and extending, before the rod first touches.
    for a in amplitudes:
        assert any(math.isclose(v, -a) for _, _, v in free), a
        assert any(math.isclose(v, a) for _, _, v in free), a
    # In contact it pressed up to the levels, then left the environment again.
    assert tr.contact_force[first_contact:].max() > 650.0
    assert not tr.in_contact[-1] and tr.u_cmd[-1] == 0.0
    # Open loop throughout: no command beyond the largest pulse opening.
    assert np.max(np.abs(tr.u_cmd)) <= max(amplitudes) + 1e-12
    # The pulses and the return stay behind the start position (until the approach, the
    # first run longer than a pulse), and never go further back than `travel`.
    options = dict(s.algorithm_options)
    approach = next(k for k, n, _ in runs if n > options['pulse_time'] / T + 1)
    assert tr.position[start:approach].max() <= p_start + 1e-9
    assert tr.position.min() >= p_start - options['travel']


def test_the_run_reaches_no_relief_and_no_end_stop_and_ends_well_within_a_minute(run):
    s, tr = run
    assert not tr.at_relief.any()
    assert 0.0 < tr.position.min() and tr.position.max() < s.plant.stroke
    last = np.nonzero(tr.u_cmd != 0.0)[0][-1]
    duration = tr.t[last] - s.start_time
    print(f'identification run on {s.plant.environment}, T_d ~ {s.deadtime + 0.03:.2f} s: '
          f'{duration:.1f} s')
    assert duration < 60.0 and last < len(tr) - 1   # done before the scenario ends


def test_every_pulse_starts_from_rest_whatever_the_deadtime():
    # With 0.6 s of software deadtime a pulse's motion starts after the pulse has ended: the
    # wait must still see it through before the next pulse.
    s = scenario(deadtime=0.6, duration=20.0)
    tr = simulate(s)
    contact = int(np.argmax(tr.in_contact))
    for k, n, u in runs_of(tr.u_cmd):
        if k >= contact:
            break
        assert abs(tr.velocity[k]) < 1e-4, (tr.t[k], u, tr.velocity[k])
        # ... and the previous motion is over within the rest before it.
        assert np.all(np.abs(tr.velocity[k - 5:k]) < 1e-4)


def test_without_an_environment_the_run_stops_with_the_valve_closed():
    s = scenario(plant=replace(scenario().plant, environment='free'), duration=40.0,
                 algorithm_options=tuple(dict(scenario().algorithm_options,
                                              approach_travel=0.002).items()))
    tr = simulate(s)
    stopped = np.nonzero(tr.u_cmd != 0.0)[0][-1] + 1
    assert stopped < len(tr) - 100 and np.all(tr.u_cmd[stopped:] == 0.0)
    p_start = tr.position[np.argmax(tr.active)]
    assert tr.position.max() < p_start + 0.002 + 0.002   # + what was in flight
    assert not tr.at_relief.any()


# ---------------------------------------------------------------- the guards, fed by hand
def excitation(**options):
    return IdentificationExcitation(ControllerParams(), MODEL, **options)


def feed(alg, n, f=0.0, position=0.1, v=0.0):
    return [alg.step(f, 0.0, v, position) for _ in range(n)]


def test_settle_then_first_pulse_retracts_at_the_smallest_opening():
    alg = excitation()
    assert set(feed(alg, 50)) == {0.0} and alg.phase == 'settle'
    u = feed(alg, 2)
    assert alg.phase == 'pulses' and u[-1] == -alg.amplitude_min
    assert alg.p_start == 0.1 and alg.f_rest == 0.0


def test_a_force_beyond_the_guard_stops_the_run_for_good():
    alg = excitation(force_guard=1000.0)
    feed(alg, 60)
    assert alg.step(1000.5, 0.0, 0.0, 0.1) == 0.0
    assert alg.phase == 'stopped' and 'force_guard' in alg.stop_reason
    assert set(feed(alg, 200)) == {0.0}      # even when the force is normal again


def test_a_retraction_ends_at_once_beyond_the_free_travel():
    alg = excitation(travel=0.01)
    feed(alg, 52)                              # settled at 0.1 m, first pulse commanded
    assert alg.step(0.0, 0.0, 0.0, 0.095) < 0.0
    assert alg.step(0.0, 0.0, 0.0, 0.0899) == 0.0   # beyond p_start - travel: valve closed


def test_a_rod_that_does_not_move_stops_the_run_with_the_valve_closed():
    alg = excitation(max_wait=0.5)
    u = feed(alg, 3000)
    assert alg.phase == 'stopped' and 'did not move' in alg.stop_reason
    assert u[-1] == 0.0 and set(u[-100:]) == {0.0}


def test_non_finite_inputs_are_refused_and_change_nothing():
    alg = excitation()
    feed(alg, 10)
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match='non-finite'):
            alg.step(bad, 0.0, 0.0, 0.1)
        with pytest.raises(ValueError, match='non-finite'):
            alg.step(0.0, 0.0, 0.0, bad)
    with pytest.raises(ValueError, match='needs the measured position'):
        alg.step(0.0, 0.0, 0.0)
    feed(alg, 40)
    assert alg.phase == 'settle'
    feed(alg, 1)
    assert alg.phase == 'pulses'               # 51 good cycles: the bad ones did not count


def test_reset_starts_the_run_over():
    alg = excitation()
    feed(alg, 80)
    alg.reset()
    assert alg.phase == 'settle' and set(feed(alg, 50)) == {0.0}


@pytest.mark.parametrize('options, match', [
    ({'amplitude_min': 0.2, 'amplitude_max': 0.1}, 'amplitude_max .* must be >= amplitude_min'),
    ({'amplitude_count': 2.5}, 'amplitude_count must be a whole number'),
    ({'amplitude_max': 0.9}, 'amplitude_max must be > 0 and <= 0.5'),
    ({'travel': -0.1}, 'option travel must be > 0'),
    ({'approach_speed': math.nan}, 'option approach_speed must be a finite number'),
    ({'force_guard': 650.0}, 'force_guard .* must be above force_high'),
    ({'max_wait': 0.1}, 'max_wait .* must exceed still_time'),
])
def test_bad_options_are_refused_naming_the_option(options, match):
    with pytest.raises(ValueError, match=match):
        make_controller('identify', ControllerParams(), MODEL, options)


def test_the_registry_lists_every_option_with_unit_and_description():
    entry = ALGORITHMS['identify']
    assert entry.cls is IdentificationExcitation and entry.kind == 'excitation'
    assert dict(entry.options) == OPTIONS
    assert PHASES[0] == 'settle' and PHASES[-1] == 'stopped'


class StickyRod:
    """A kinematic rod: speed ``gain u`` after ``delay`` periods, none below ``stick``."""

    def __init__(self, stick, gain=1.0, delay=5, contact=None, stiffness=5e5):
        self.stick, self.gain, self.contact, self.stiffness = stick, gain, contact, stiffness
        self.queue = [0.0] * delay
        self.position = 0.1

    def force(self):
        if self.contact is None or self.position <= self.contact:
            return 0.0
        return self.stiffness * (self.position - self.contact)

    def run(self, alg, cycles):
        commands = []
        for _ in range(cycles):
            u = alg.step(self.force(), 0.0, 0.0, self.position)
            commands.append(u)
            self.queue.append(u)
            applied = self.queue.pop(0)
            if abs(applied) >= self.stick:
                self.position += T * self.gain * applied
        return commands


def test_a_sticking_rod_gets_at_most_four_times_the_approach_opening_then_the_run_stops():
    # The pulses (>= 0.01) move it, the approach's tiny opening does not: the opening grows
    # by half per max_wait up to four times the planned one, and the run then stops.
    alg = excitation(max_wait=0.5)
    rod = StickyRod(stick=0.009)
    commands = rod.run(alg, 6000)
    assert alg.phase == 'stopped' and 'does not move at the approach opening' in \
        alg.stop_reason
    planned = alg.amplitude_min * alg.approach_speed / alg.speeds[alg.amplitude_min]
    approach = [u for u in commands if 0.0 < u < alg.amplitude_min * 0.999]
    assert approach and min(approach) == pytest.approx(planned)
    assert max(approach) <= 4.0 * planned + 1e-15
    assert commands[-1] == 0.0


def test_on_a_kinematic_rod_the_run_reaches_the_press_steps_and_releases():
    alg = excitation(max_wait=0.5)
    rod = StickyRod(stick=0.0, contact=0.1003)
    commands = rod.run(alg, 8000)
    assert alg.phase == 'done' and commands[-1] == 0.0
    forces = [f for _, f, _ in alg.points]
    assert max(forces) > 650.0 and alg.stiffness == pytest.approx(5e5, rel=0.02)
    assert alg.deadtime_bound == pytest.approx(5 * T, abs=2 * T)
