"""
The test lanes' wall time, each lane run as a child process from the repository root.

``make test-fast``, ``make test`` (quiet and beside two busy loops) and ``make docs-check``.

Not part of a plain ``make bench`` (it runs the whole suite several times, 20-40 min): run it
with ``make bench BENCH=suite``. The goals are the project's: ``make test`` at most 5 min on a
quiet 2-core machine and at most 10 min with two busy-loop processes beside it, and passing
every time. ``BENCH_SUITE_LOADED_RUNS`` (default 1) repeats the loaded run; every run's outcome
(pytest's closing line) is in the figure's note, so a failure under load shows in the table.
"""

import os
from pathlib import Path
import re
import subprocess
import time

from bench.report import figure, LoadWatch

ROOT = Path(__file__).resolve().parents[1]
NO_FLOOR = "the lane's work is its tests"


def run(target):
    """Run ``make <target>``; return (wall seconds, exit code, pytest's closing line)."""
    start = time.monotonic()
    # HFC_BENCH_SUITE: the suite's checks of bench/results.json allow the section this
    # measurement has not written yet (test/package/test_bench_results.py).
    env = dict(os.environ, HFC_BENCH_SUITE='1')
    proc = subprocess.run(['make', target], cwd=ROOT, capture_output=True, text=True, env=env)
    wall = time.monotonic() - start
    lines = [ln for ln in (proc.stdout + proc.stderr).splitlines()
             if re.search(r'\d+ (passed|failed)', ln)]
    closing = lines[-1].strip('= ') if lines else f'no pytest summary (exit {proc.returncode})'
    return wall, proc.returncode, closing


def busy_loops(n=2):
    """Start ``n`` processes that spin forever (the loaded machine of the goal)."""
    return [subprocess.Popen(['python3', '-c', 'while True: pass']) for _ in range(n)]


def report(fid, label, target, goal_s=None, loops=0, runs=1):
    """Run ``target`` ``runs`` times (with ``loops`` busy loops) and report the slowest."""
    spinners = busy_loops(loops) if loops else []
    try:
        load = LoadWatch()
        outcomes = [run(target) for _ in range(runs)]
    finally:
        for p in spinners:
            p.kill()
            p.wait()
    walls = [w for w, _, _ in outcomes]
    failed = sum(rc != 0 for _, rc, _ in outcomes)
    note = '; '.join(f'{w / 60:.1f} min: {c}' for w, _, c in outcomes)
    if runs > 1:
        note = f'{runs} runs, {failed} failed; ' + note
    goal = None
    if goal_s is not None:
        goal = (f'<= {goal_s / 60:.0f} min, passing',
                lambda v, ok=(failed == 0): ok and v <= goal_s)
    figure(fid, label, max(walls), ' s', floor_reason=NO_FLOOR, goal=goal,
           load=load.mean(), note=note)


def main():
    """Time the three lanes."""
    loaded_runs = int(os.environ.get('BENCH_SUITE_LOADED_RUNS', '1'))
    report('suite.test_fast', '`make test-fast`', 'test-fast')
    report('suite.test', '`make test`, quiet machine', 'test', goal_s=300)
    report('suite.test_loaded', '`make test`, two busy loops beside it', 'test', goal_s=600,
           loops=2, runs=loaded_runs)
    report('suite.docs_check', '`make docs-check` (every study recomputed)', 'docs-check')
