"""Small timing helpers shared by the benchmarks."""

import time

import numpy as np


def per_call_times(fn, args_list, repeat=1):
    """
    Time each call ``fn(*args)`` individually; return the durations in microseconds.

    ``time.perf_counter_ns`` brackets every call, so the figures include about 0.05-0.1 us of
    timer overhead (printed by :func:`timer_overhead_us`).
    """
    clock = time.perf_counter_ns
    out = np.empty(len(args_list) * repeat)
    i = 0
    for _ in range(repeat):
        for args in args_list:
            t0 = clock()
            fn(*args)
            out[i] = clock() - t0
            i += 1
    return out / 1e3


def timer_overhead_us(n=100000):
    """Return the median cost of an empty timed bracket (us)."""
    return float(np.median(per_call_times(lambda: None, [()] * n)))


def summary(name, us):
    """Format median / p99 / mean of per-call times in microseconds."""
    return (f'{name:<44s} median {np.median(us):7.2f} us   p99 {np.percentile(us, 99):7.2f} us'
            f'   mean {np.mean(us):7.2f} us   (n = {len(us)})')
