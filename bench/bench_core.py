"""
Controller core: time per call of ``theta_s`` and ``ForceController.step``.

Goal (issue 2): ``step`` with the stabilizer on and ``T^_d = 0.6 s`` under 10 us median in
CPython (the 10 ms control period must not spend more than 0.1 % in the controller).
"""

import math
import platform

from bench.timing import per_call_times, summary, timer_overhead_us
from hydro_force_control.controller import ControllerParams, ForceController
from hydro_force_control.hydraulics import QuasiStaticModel
import numpy as np

N = 200000


def main():
    """Print the figures."""
    rng = np.random.default_rng(1)
    model = QuasiStaticModel()
    print(f'Python {platform.python_version()} on {platform.machine()}; timer overhead '
          f'{timer_overhead_us():.3f} us per call (included below)')
    # theta_s over the region the controller uses: |v| <= 25 mm/s, f in [0, 1500] N.
    vs = rng.uniform(-0.025, 0.02, N)
    fs = rng.uniform(0.0, 1500.0, N)
    args = list(zip(vs.tolist(), fs.tolist()))
    print(summary('theta_s(v, f)', per_call_times(model.theta_s, args)))
    for stabilizer in (True, False):
        ctrl = ForceController(ControllerParams(stabilizer_enabled=stabilizer,
                                                estimated_deadtime=0.6), model)
        t = np.arange(N) * 0.01
        f = 500.0 + 200.0 * np.sin(2.0 * math.pi * 0.5 * t) + rng.normal(0.0, 5.0, N)
        f_d = np.where((t % 10.0) < 5.0, 700.0, 200.0)
        v = rng.normal(0.0, 1e-3, N)
        args = list(zip(f.tolist(), f_d.tolist(), v.tolist()))
        label = ('step, stabilizer on, T^_d = 0.6 s' if stabilizer
                 else 'step, stabilizer off (eq. 13)')
        us = per_call_times(ctrl.step, args)
        print(summary(label, us))
        if stabilizer:
            print(f'  -> {100.0 * np.median(us) * 1e-6 / 0.01:.3f} % of the 10 ms period '
                  '(goal: median < 10 us, < 0.1 %)')


if __name__ == '__main__':
    main()
