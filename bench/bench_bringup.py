"""
bringup memory: the resident set size of the bringup process over long runs.

Runs ``bringup`` twice as a child process: a lockstep run of the E3 scenario for
``BENCH_BRINGUP_LOCKSTEP_SECONDS`` s of sim time (default 120) and a real-time run with a
constant ``--target`` for ``BENCH_BRINGUP_REALTIME_SECONDS`` s (default 60). VmRSS of the
bringup process (its recorder node and the trace; the three nodes are separate processes) is
sampled every 0.5 s of wall time; reported is the peak beside the floor, the peak RSS of a bare
rclpy process (:func:`bench.timing.bare_rclpy_rss`), with the RSS at 10 s and later marks, at
the last sample before exit, the number of samples and the run's sample count.
"""

import json
import os
from pathlib import Path
import subprocess
import sys
import time

from bench.report import figure, LoadWatch
from bench.timing import bare_rclpy_rss, rss_mib

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_PERIOD = 0.5


def measure(args):
    """Run ``bringup <args>``; return (samples [(wall s, RSS MiB)], summary dict or None)."""
    proc = subprocess.Popen([sys.executable, '-m', 'hydro_force_control.tools.bringup', *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=os.environ.copy())
    start = time.monotonic()
    samples = []
    while proc.poll() is None:
        rss = rss_mib(proc.pid)
        if rss is not None:
            samples.append((time.monotonic() - start, rss))
        time.sleep(SAMPLE_PERIOD)
    out, err = proc.communicate()
    try:
        summary = json.loads(out)
    except ValueError:
        summary = None
        print(f'  bringup failed (exit {proc.returncode}): {err.strip()[-500:]}')
    return samples, summary


def report(fid, label, samples, summary, floor, load):
    """Report the peak RSS of one run beside the bare rclpy process, with its profile."""
    if not samples:
        figure(fid, label, float('nan'), ' MiB peak RSS', floor, load=load,
               floor_label='bare rclpy process', note='no samples')
        return
    end = samples[-1][0]
    marks = sorted({10.0} | {end * f for f in (0.25, 0.5, 0.75, 0.95) if end * f > 10.0})
    profile = ', '.join(f'{next(r for t, r in samples if t >= m):.1f} at {m:.0f} s'
                        for m in marks if m <= end)
    n = summary.get('samples') if summary else '?'
    figure(fid, label, max(r for _, r in samples), ' MiB peak RSS', floor, load=load,
           floor_label='bare rclpy process',
           note=f'RSS (MiB) {profile}, {samples[-1][1]:.1f} at the end ({end:.0f} s); '
           f'{len(samples)} samples every {SAMPLE_PERIOD} s; trace of {n} samples')


def main():
    """Measure and print the RSS of a lockstep and a real-time bringup run."""
    lockstep = float(os.environ.get('BENCH_BRINGUP_LOCKSTEP_SECONDS', '120'))
    real_time = float(os.environ.get('BENCH_BRINGUP_REALTIME_SECONDS', '60'))
    scenario = str(ROOT / 'config' / 'scenarios' / 'E3.yaml')
    floor = bare_rclpy_rss()
    if lockstep > 0:
        load = LoadWatch()
        samples, summary = measure(['--scenario', scenario, '--run', 'Td=0.3', '--lockstep',
                                    '--duration', str(lockstep)])
        report('bringup.rss_lockstep', f'bringup memory, lockstep E3, {lockstep:g} s sim time',
               samples, summary, floor, load.mean())
    if real_time > 0:
        load = LoadWatch()
        samples, summary = measure(['--target', '500', '--duration', str(real_time)])
        report('bringup.rss_real_time', f'bringup memory, real time, --target 500, '
               f'{real_time:g} s', samples, summary, floor, load.mean())


if __name__ == '__main__':
    main()
