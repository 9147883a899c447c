"""
The fault campaign: every fault case the package must survive, as data over the test suite.

Each row names a category, what is tried and the tests (``file::name`` prefixes) that try it
against the real code (the nodes over real DDS where the case is about a node). The conftest
marks those tests ``fault``, so ``make test`` runs every fast case; ``make faults``
(``python test/fault_campaign.py``) runs them all, adds the measured figures of the fault
benchmarks (``bench/bench_faults.py``: kill -9 of a peer, relay floods) and rewrites the table
in docs/safety.md between ``<!-- campaign:start -->`` and ``<!-- campaign:end -->``.
"""

import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile

ROOT = Path(__file__).resolve().parents[1]

# (category, cases tried, test prefixes). A prefix matches a test's node id from its file on.
CAMPAIGN = (
    ('Upstream death (kill -9)', 'controller, relay or plant killed; valve closed by the '
     'watchdogs, fails closed on stale sensors, restart resumes',
     ('ros/test_watchdog.py::', 'ros/test_e2e.py::test_real_time_control_plant_kill')),
    ('Recorder killed or stopped', 'kill -9, SIGINT, SIGTERM of `bag record`; bag reindexed',
     ('bag/test_bag_ros.py::test_recorder_stops', 'bag/test_bag_ros.py::test_sigint_ends',
      'bag/test_bag.py::test_reindex')),
    ('Implausible sensors', '0 Pa (broken wire), -1e6 Pa, 1e12 Pa, jumps, 1e300 m/s; one '
     'glitch; rate limit after an outage',
     ('core/test_control_loop.py::test_an_implausible', 'core/test_control_loop.py::test_a_',
      'core/test_control_loop.py::test_one_glitch', 'core/test_control_loop.py::test_an_imp',
      'ros/test_node_controller.py::test_an_implausible')),
    ('Non-finite input', 'NaN/inf targets, pressures, positions, velocities, commands',
     ('ros/test_node_controller.py::test_non_finite', 'ros/test_watchdog.py::test_watchdog_c',
      'ros/test_node_relay.py::test_out_of_range')),
    ('No input can raise out of a cycle', 'property tests over the whole float range '
     '(theta_s, the controller step, the control cycle of every algorithm); an exception '
     'inside a cycle',
     ('core/test_control_loop.py::test_theta_s', 'core/test_control_loop.py::test_the_contr',
      'core/test_control_loop.py::test_no_input', 'core/test_control_loop.py::test_an_exc')),
    ('Stale and resumed sensors', 'absent, stopped, resumed sensor streams; time jumping back',
     ('ros/test_node_controller.py::test_fails_closed', 'ros/test_node_controller.py::test_co',
      'ros/test_node_controller.py::test_resumed', 'core/test_node_supervisor.py::')),
    ('Wrong joint', 'joint_states without the configured joint; the joint at another index',
     ('core/test_control_loop.py::test_joint_states', 'core/test_control_loop.py::test_the_na',
      'ros/test_node_controller.py::test_joint_states')),
    ('Two commanders', 'a second publisher on valve_command; valve_command without subscriber',
     ('ros/test_node_controller.py::test_a_second', 'ros/test_node_controller.py::test_a_com',
      'core/test_control_loop.py::test_an_interlock')),
    ('Relay: floods, range, silence, late', 'flood, out-of-range and late commands, '
     'overwritten commands, silent input, bad delays',
     ('ros/test_node_relay.py::', 'core/test_deadtime.py::')),
    ('Signals', 'SIGINT/SIGTERM at any moment (imports, start-up, teardown), SIGINT ignored',
     ('ros/test_node_signals.py::', 'ros/test_e2e.py::test_all_nodes_exit_zero')),
    ('Parameter names, types and files', 'misspelled names, wrong types (file and -p, both '
     'orders), other-node blocks, empty/scalar files, malformed files, runtime unknown names',
     ('ros/test_node_parameters_strict.py::', 'ros/test_paramcheck_rcl.py::',
      'ros/test_node_controller.py::test_invalid_startup',
      'ros/test_node_controller.py::test_malformed', 'ros/test_node_controller.py::test_alg')),
    ('Bad bags and files', 'missing topics, wrong types, malformed bags and params, missing '
     'rosbags/mcap, unknown replay parameters',
     ('bag/test_bag.py::test_bad_input', 'bag/test_bag.py::test_bags_without',
      'bag/test_bag.py::test_bag_without', 'bag/test_bag.py::test_replay_refuses')),
    ('Full disk', '`bag record` when the file system refuses to grow (one line, the flushed '
     'part recovered by `bag reindex`)',
     ('bag/test_bag_ros.py::test_a_full_disk',)),
    ('Bounded memory', 'bringup streams its trace to disk',
     ('tools/test_bringup_stream.py::',)),
    ('Out-of-range and negative targets', '1e9 N, -1e9 N, -1 N, just above the range, NaN/inf '
     '(refused, not clamped: the last valid target kept, ERROR naming the value); refused before '
     'any valid one; a profile leaving the range; a new range excluding the held target; a '
     'range outside force_limits() (refused at start-up and on change)',
     ('core/test_control_loop.py::test_targets_', 'core/test_control_loop.py::test_target_range',
      'ros/test_node_controller.py::test_out_of_range',
      'ros/test_node_controller.py::test_the_target_range')),
    ('Restart without a target', 'a started or restarted controller that has no target keeps '
     'u = 0 with a WARN "waiting for target_force" (not f_d = 0 N); a late-joining controller '
     'gets a target published once before it started (transient local); a controller process '
     'killed -9 and restarted gets the target sent once',
     ('core/test_control_loop.py::test_without_a_target',
      'ros/test_node_controller.py::test_a_late_joining',
      'ros/test_node_controller.py::test_a_restarted',
      'ros/test_stop_closes_valve.py::test_a_restarted')),
)

REPORT_ENV = 'HFC_FAULT_REPORT'


def case_of(nodeid):
    """Return the campaign row of a test node id (``test/...::name``), or None."""
    rel = nodeid.split('test/', 1)[-1]
    for row in CAMPAIGN:
        if any(rel.startswith(prefix) for prefix in row[2]):
            return row
    return None


def _run_tests(report):
    env = dict(os.environ, **{REPORT_ENV: str(report)})
    cmd = [sys.executable, '-m', 'pytest', '-q', '-m', 'fault', '-p', 'no:cacheprovider',
           str(ROOT / 'test')]
    return subprocess.run(cmd, cwd=ROOT, env=env).returncode


def _figures():
    # The kill -9 and flood figures of the fault bench (real node processes, measured now).
    cmd = [sys.executable, '-m', 'bench', 'faults']
    result = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    return result.stdout.strip()


def rows(results):
    """Return the campaign table's rows of ``{nodeid: outcome}``: category, tried, tests, held."""
    out = []
    for category, tried, _ in CAMPAIGN:
        mine = {n: o for n, o in results.items() if (case_of(n) or ('',))[0] == category}
        held = sum(o == 'passed' for o in mine.values())
        bad = sorted(n.split('::', 1)[-1] for n, o in mine.items() if o != 'passed')
        out.append([category, tried, str(len(mine)), str(held), ', '.join(bad) if bad else '-'])
    return out


def render(results):
    """Return the campaign table (markdown) of ``{nodeid: outcome}``."""
    from hydro_force_control.text import markdown_table
    return markdown_table(('Category', 'Cases tried', 'Tests', 'Held', 'Not held'), rows(results))


def main():
    """Run the campaign, write docs/safety.md's table; return 0 when every case held."""
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / 'faults.json'
        rc = _run_tests(report)
        results = json.loads(report.read_text()) if report.exists() else {}
    figures = _figures() if '--no-bench' not in sys.argv else ''
    # docs/safety.md shows this file (`make docs`, run by `make faults`, rewrites it).
    results_file = ROOT / 'docs' / 'results' / 'faults.json'
    results_file.write_text(json.dumps({
        'study': 'faults', 'command': 'make faults',
        'values': {'cases': {'value': rows(results), 'unit': '',
                             'what': 'per category: name, cases tried, tests, held, not held'},
                   'bench': {'value': figures, 'unit': '',
                             'what': 'the output of python -m bench faults in the same run'}}},
        indent=1, sort_keys=True) + '\n')
    print(render(results))
    return 0 if rc == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
