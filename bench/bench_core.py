"""
Controller core: time per call of ``theta_s`` and ``ForceController.step``.

Goal (issue 2): ``step`` with the stabilizer on and ``T^_d = 0.6 s`` under 10 us median in
CPython (the 10 ms control period must not spend more than 0.1 % in the controller).

Floor: the same timed call of a bound method that takes the same arguments and does nothing
(:class:`_Bare`), so the ratio is the work of the call above Python's call overhead and the
timer bracket.
"""

import math
import platform

from bench.report import figure, percentiles
from bench.timing import per_call_times, timer_overhead_us
from hydro_force_control.controller import ControllerParams, ForceController
from hydro_force_control.hydraulics import QuasiStaticModel
import numpy as np

N = 200000
GOAL_STEP = ('median < 10 us', lambda v: v < 10.0)
FLOOR_LABEL = 'a bare method, same arguments'


class _Bare:
    """The floor: the same call signatures as the measured methods, no work."""

    def theta_s(self, v, f):
        """Return 0.0 (takes what ``QuasiStaticModel.theta_s`` takes)."""
        return 0.0

    def step(self, f, f_d, v):
        """Return 0.0 (takes what ``ForceController.step`` takes)."""
        return 0.0


def main():
    """Print the figures."""
    rng = np.random.default_rng(1)
    model = QuasiStaticModel()
    bare = _Bare()
    print(f'Python {platform.python_version()} on {platform.machine()}; timer overhead '
          f'{timer_overhead_us():.3f} us per call (included in figures and floors)')
    # theta_s over the region the controller uses: |v| <= 25 mm/s, f in [0, 1500] N.
    vs = rng.uniform(-0.025, 0.02, N)
    fs = rng.uniform(0.0, 1500.0, N)
    args = list(zip(vs.tolist(), fs.tolist()))
    figure('core.theta_s', '`theta_s(v, f)`', percentiles(per_call_times(model.theta_s, args)),
           ' us', percentiles(per_call_times(bare.theta_s, args)), key='p50',
           floor_label=FLOOR_LABEL)
    for stabilizer in (True, False):
        ctrl = ForceController(ControllerParams(stabilizer_enabled=stabilizer,
                                                estimated_deadtime=0.6), model)
        t = np.arange(N) * 0.01
        f = 500.0 + 200.0 * np.sin(2.0 * math.pi * 0.5 * t) + rng.normal(0.0, 5.0, N)
        f_d = np.where((t % 10.0) < 5.0, 700.0, 200.0)
        v = rng.normal(0.0, 1e-3, N)
        args = list(zip(f.tolist(), f_d.tolist(), v.tolist()))
        us = percentiles(per_call_times(ctrl.step, args))
        floor = percentiles(per_call_times(bare.step, args))
        if stabilizer:
            figure('core.step_stabilizer_on', '`ForceController.step`, stabilizer on, '
                   'T^_d = 0.6 s', us, ' us', floor, GOAL_STEP, key='p50',
                   floor_label=FLOOR_LABEL,
                   note=f'{100.0 * us["p50"] * 1e-6 / 0.01:.3f} % of the 10 ms period')
        else:
            figure('core.step_stabilizer_off', '`ForceController.step`, stabilizer off '
                   '(eq. 13)', us, ' us', floor, key='p50', floor_label=FLOOR_LABEL)


if __name__ == '__main__':
    main()
