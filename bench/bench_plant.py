"""
Plant and offline closed loop: real-time factors and the wall time of ``experiments all``.

Goal (issue 3): >= 20x real time on one core; the whole E0-E5 suite in under a minute.

Floors: ``plant.advance`` beside the same ``advance`` of the same plant with its physics
taken out (the backward-Euler step replaced by an empty function: the command clipping, the
transport-delay split, the sub-step loop and the noise draw remain), so the ratio is the cost
of the physics; ``experiments all --jobs 2`` beside the one-core time divided by the cores it
may use (perfect scaling). The closed loop and the one-core suite have no bare version: their
work is the plant's and the controller's, whose floors are printed here and by ``bench core``.
"""

import os
import tempfile
import time

from bench.report import figure, percentiles
from bench.timing import per_call_times
from hydro_force_control.sim.plant import HydraulicPlant
from hydro_force_control.sim.simulation import simulate
from hydro_force_control.study.experiments import experiment_path, load_experiment
from hydro_force_control.tools.experiments import main as run_all

GOAL_REAL_TIME = ('>= 20x', lambda v: v >= 20.0)
GOAL_SUITE = ('< 60 s', lambda v: v < 60.0)


def _no_physics(h, cmd):
    """Stand in for the plant's backward-Euler step: same arguments, no work."""


def main():
    """Print the figures."""
    label, scenario = load_experiment(experiment_path('E1')).runs[0]
    t0 = time.perf_counter()
    trace = simulate(scenario)
    wall = time.perf_counter() - t0
    figure('plant.closed_loop_e1', f'closed loop E1 {label} (offline: controller + delay + '
           'plant)', scenario.duration / wall, 'x real time', goal=GOAL_REAL_TIME,
           floor_reason="its work is the plant's and the controller's; their floors are in "
           'this table', note=f'{scenario.duration:.0f} s simulated in {wall:.2f} s')
    T = scenario.controller.period
    args = [(float(u), T) for u in trace.u_applied]
    plant = HydraulicPlant(scenario.plant)
    us = per_call_times(plant.advance, args)
    bare = HydraulicPlant(scenario.plant)
    bare._step = _no_physics        # the instance attribute shadows the method in _integrate
    floor = per_call_times(bare.advance, args)
    figure('plant.advance', f'plant alone: `advance(u, {T:g})`, E1 commands replayed',
           percentiles(us), ' us', percentiles(floor), key='p50',
           floor_label='the same advance without the physics',
           note=f'{scenario.duration / (us.sum() * 1e-6):.0f}x real time at internal step '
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
    figure('plant.experiments_all', f'`experiments all` ({simulated:.0f} simulated s), one '
           'core', wall1, ' s', goal=GOAL_SUITE,
           floor_reason='its work is its simulations (floors above)',
           note=f'{simulated / wall1:.0f}x real time')
    cores = min(2, os.cpu_count() or 1)
    figure('plant.experiments_all_jobs2', '`experiments all --jobs 2`', wall2, ' s',
           wall1 / cores, GOAL_SUITE, floor_label=f'one-core time / {cores} (perfect scaling)')


if __name__ == '__main__':
    main()
