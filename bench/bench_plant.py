"""
Plant and offline closed loop: real-time factors and the wall time of ``experiments all``.

Goal (issue 3): >= 20x real time on one core; the whole E0-E5 suite in under a minute.
"""

import tempfile
import time

from hydro_force_control.sim.plant import HydraulicPlant
from hydro_force_control.sim.simulation import simulate
from hydro_force_control.study.experiments import experiment_path, load_experiment
from hydro_force_control.tools.experiments import main as run_all


def main():
    """Print the figures."""
    label, scenario = load_experiment(experiment_path('E1')).runs[0]
    t0 = time.perf_counter()
    trace = simulate(scenario)
    wall = time.perf_counter() - t0
    print(f'closed loop E1 {label}: {scenario.duration:.0f} s simulated in {wall:.2f} s '
          f'-> {scenario.duration / wall:.1f}x real time (controller + delay + plant)')
    plant = HydraulicPlant(scenario.plant)
    T = scenario.controller.period
    t0 = time.perf_counter()
    for u in trace.u_applied:
        plant.advance(float(u), T)
    wall = time.perf_counter() - t0
    per_call = wall / len(trace.u_applied) * 1e3
    print(f'plant alone, E1 commands replayed: {scenario.duration / wall:.1f}x real time, '
          f'{per_call:.3f} ms per advance(u, {T} s) at internal step '
          f'{scenario.plant.internal_step:g} s')
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        run_all(['all', '--out', out, '--jobs', '1'])
        wall1 = time.perf_counter() - t0
        t0 = time.perf_counter()
        run_all(['all', '--out', out, '--jobs', '2'])
        wall2 = time.perf_counter() - t0
    simulated = sum(s.duration for e in ('E0', 'E1', 'E2', 'E3', 'E4', 'E5')
                    for _, s in load_experiment(experiment_path(e)).runs)
    print(f'experiments all: {simulated:.0f} simulated s in {wall1:.1f} s on one core '
          f'({simulated / wall1:.0f}x real time), {wall2:.1f} s with --jobs 2 (goal < 60 s)')


if __name__ == '__main__':
    main()
