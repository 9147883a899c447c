"""Small timing and process helpers shared by the benchmarks."""

import os
from pathlib import Path
import signal
import subprocess
import sys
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


def stop(proc, sig=signal.SIGINT):
    """Stop a child process with ``sig`` (then SIGKILL after 10 s); wait for it."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def cpu_seconds(pid):
    """Return utime + stime of process ``pid`` (s); 0.0 when it is gone."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            parts = f.read().rsplit(')', 1)[1].split()
    except OSError:
        return 0.0
    return (int(parts[11]) + int(parts[12])) / os.sysconf('SC_CLK_TCK')


def rss_mib(pid):
    """Return the resident set size (VmRSS) of process ``pid`` in MiB; None when it is gone."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


ROOT = Path(__file__).resolve().parents[1]


def bare_rclpy_rss(seconds=5.0, period=0.5):
    """
    Return the peak RSS (MiB) of a bare rclpy process: the memory floor of a node process.

    The bare echo of the ROS bench (``python -m bench.bench_ros echo``: rclpy, one node, the
    package's sensor subscriptions and a publisher, spinning), sampled every ``period`` s for
    ``seconds``: what any process of the graph costs before it does its own work.
    """
    proc = subprocess.Popen([sys.executable, '-m', 'bench.bench_ros', 'echo'],
                            env=os.environ.copy(), cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    peak = float('nan')
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end and proc.poll() is None:
            rss = rss_mib(proc.pid)
            if rss is not None:
                peak = rss if peak != peak else max(peak, rss)
            time.sleep(period)
    finally:
        stop(proc)
    return peak
