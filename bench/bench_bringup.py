"""
bringup memory: the resident set size of the bringup process over long runs.

Runs ``bringup`` twice as a child process: a lockstep run of the E3 scenario for
``BENCH_BRINGUP_LOCKSTEP_SECONDS`` s of sim time (default 120) and a real-time run with a
constant ``--target`` for ``BENCH_BRINGUP_REALTIME_SECONDS`` s (default 60). VmRSS of the
bringup process (its recorder node and the trace; the three nodes are separate processes) is
sampled every 0.5 s of wall time; printed are the RSS at 10 s, at the last sample before exit
and the peak, with the number of samples and the run's sample count from its summary.
"""

import json
import os
from pathlib import Path
import subprocess
import sys
import time

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_PERIOD = 0.5


def _rss_mib(pid):
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def measure(args):
    """Run ``bringup <args>``; return (samples [(wall s, RSS MiB)], summary dict or None)."""
    proc = subprocess.Popen([sys.executable, '-m', 'hydro_force_control.tools.bringup', *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=os.environ.copy())
    start = time.monotonic()
    samples = []
    while proc.poll() is None:
        rss = _rss_mib(proc.pid)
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


def report(label, samples, summary):
    """Print the RSS figures of one run."""
    if not samples:
        print(f'{label}: no samples')
        return
    end = samples[-1][0]
    marks = sorted({10.0} | {end * f for f in (0.25, 0.5, 0.75, 0.95) if end * f > 10.0})
    profile = ', '.join(f'{next(r for t, r in samples if t >= m):.1f} at {m:.0f} s'
                        for m in marks if m <= end)
    n = summary.get('samples') if summary else '?'
    print(f'{label}: RSS (MiB) {profile}, {samples[-1][1]:.1f} at the end ({end:.0f} s), peak '
          f'{max(r for _, r in samples):.1f} ({len(samples)} samples every {SAMPLE_PERIOD} s; '
          f'trace of {n} samples)')


def main():
    """Measure and print the RSS of a lockstep and a real-time bringup run."""
    lockstep = float(os.environ.get('BENCH_BRINGUP_LOCKSTEP_SECONDS', '120'))
    real_time = float(os.environ.get('BENCH_BRINGUP_REALTIME_SECONDS', '60'))
    scenario = str(ROOT / 'config' / 'scenarios' / 'E3.yaml')
    if lockstep > 0:
        report(f'lockstep E3, {lockstep:g} s sim time',
               *measure(['--scenario', scenario, '--run', 'Td=0.3', '--lockstep', '--duration',
                         str(lockstep)]))
    if real_time > 0:
        report(f'real time, --target 500, {real_time:g} s',
               *measure(['--target', '500', '--duration', str(real_time)]))


if __name__ == '__main__':
    main()
