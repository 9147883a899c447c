"""
``bench/results.json``: the figures of the last ``python -m bench`` run of each section.

``python -m bench [SECTION ...]`` replaces the sections it ran (their figures, the date, the
machine and the load average) and keeps the others. The benchmark tables of the README,
docs/ros.md and docs/bags.md are rendered from this file (:func:`render`, through
``hydro_force_control.tools.docs``), so every benchmark figure in the docs comes from a run.
No ROS import here: the docs renderer runs without ROS.
"""

import datetime
import json
import math
import os
from pathlib import Path
import platform

from bench.report import value_text

PATH = Path(__file__).resolve().parent / 'results.json'
VERSION = 1
# Every figure record has these keys (bench.report.figure writes them).
FIGURE_KEYS = ('id', 'name', 'value', 'unit', 'key', 'floor', 'floor_label', 'floor_reason',
               'ratio', 'goal', 'met', 'load', 'note')
SECTION_KEYS = ('date', 'cores', 'machine', 'python', 'load_start', 'load_end', 'figures')


def load(path=PATH):
    """Return the results (``{'version', 'sections': {name: section}}``); empty if absent."""
    path = Path(path)
    if not path.exists():
        return {'version': VERSION, 'sections': {}}
    return json.loads(path.read_text())


def section_record(figures, load_start, load_end):
    """Return one section's record: its figures and the run's date, machine and load."""
    return {'date': datetime.datetime.now().astimezone().isoformat(timespec='seconds'),
            'cores': os.cpu_count(), 'machine': platform.machine(),
            'python': platform.python_version(),
            'load_start': [round(x, 2) for x in load_start],
            'load_end': [round(x, 2) for x in load_end], 'figures': figures}


def update(name, record, path=PATH):
    """Replace section ``name`` of the results file with ``record``; keep the others."""
    results = load(path)
    results['version'] = VERSION
    results['sections'][name] = record
    results['sections'] = dict(sorted(results['sections'].items()))
    Path(path).write_text(json.dumps(results, indent=1, allow_nan=False) + '\n')


def _is_number(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _value_ok(value):
    if isinstance(value, dict):
        return {'p50', 'p99', 'n'} <= set(value) and isinstance(value['n'], int) and (
            value['n'] == 0 or (_is_number(value['p50']) and _is_number(value['p99'])))
    return value is None or _is_number(value)


def problems(results):
    """Return what is wrong with a results dict (one line each; empty when well-formed)."""
    out = []
    sections = results.get('sections')
    if results.get('version') != VERSION or not isinstance(sections, dict):
        return [f'not a version-{VERSION} results file with sections']
    seen = set()
    for name, sec in sections.items():
        missing = [k for k in SECTION_KEYS if k not in sec]
        if missing:
            out.append(f'section {name}: missing {missing}')
            continue
        for fig in sec['figures']:
            fid = fig.get('id', '?')
            missing = [k for k in FIGURE_KEYS if k not in fig]
            if missing:
                out.append(f'{fid}: missing {missing}')
                continue
            if fid in seen:
                out.append(f'{fid}: twice')
            seen.add(fid)
            if not fid.startswith(f'{name}.'):
                out.append(f'{fid}: not in section {name}')
            if not _value_ok(fig['value']):
                out.append(f'{fid}: value {fig["value"]!r} is not a number or percentiles')
            if fig['floor'] is None and not fig['floor_reason']:
                out.append(f'{fid}: neither a floor nor the reason there is none')
            if fig['floor'] is not None and not _value_ok(fig['floor']):
                out.append(f'{fid}: floor {fig["floor"]!r} is not a number or percentiles')
            if fig['goal'] is None and fig['met'] is not None:
                out.append(f'{fid}: a verdict without a goal')
            if not _is_number(fig['load']):
                out.append(f'{fid}: no load average')
    return out


def figures(results):
    """Return ``{figure id: record}`` over every section."""
    return {f['id']: f for sec in results['sections'].values() for f in sec['figures']}


# The generated tables: marker name -> ids of the figures, in order ('section.*': all of a
# section's figures whose id starts so, in the order they were reported).
TABLES = {
    'bench': ('core.step_stabilizer_on', 'core.theta_s', 'plant.closed_loop_e1',
              'plant.advance', 'plant.experiments_all', 'plant.experiments_all_jobs2',
              'ros.latency', 'ros.jitter', 'ros.latency_loaded', 'ros.jitter_loaded',
              'ros.latency_loaded_rt', 'ros.jitter_loaded_rt', 'ros.relay_error',
              'ros.controller_cpu', 'ros.lockstep_events', 'ros.lockstep_single_process',
              'bag.record_20x', 'bag.record_40x', 'bag.play_memory', 'bag.replay_state',
              'bringup.rss_lockstep', 'faults.u_zero_controller_45ms',
              'faults.u_zero_deadtime_relay_350ms'),
    'bench-ros': ('ros.latency', 'ros.jitter', 'ros.controller_cpu', 'ros.latency_loaded',
                  'ros.jitter_loaded', 'ros.controller_cpu_loaded', 'ros.latency_loaded_rt',
                  'ros.jitter_loaded_rt', 'ros.controller_cpu_loaded_rt', 'ros.relay_error',
                  'ros.relay_error_end_to_end'),
    'bench-lockstep': ('ros.lockstep_ring_before', 'ros.lockstep_single_threaded',
                       'ros.lockstep_events_async', 'ros.lockstep_events',
                       'ros.lockstep_single_process', 'bringup.rss_lockstep',
                       'bringup.rss_real_time'),
    'bench-suite': ('suite.test_fast', 'suite.test', 'suite.test_loaded', 'suite.docs_check'),
    'bench-bag': ('bag.record_*', 'bag.record_sim_time', 'bag.play_memory', 'bag.decode',
                  'bag.replay_state', 'bag.replay_sensors'),
}


def table_ids(name, results):
    """Return the figure ids of table ``name`` (wildcards expanded against ``results``)."""
    known = list(figures(results))
    out = []
    for fid in TABLES[name]:
        if fid.endswith('*'):
            out += [k for k in known if k.startswith(fid[:-1]) and k not in TABLES[name]]
        else:
            out.append(fid)
    return out


def _floor_cell(fig):
    if fig['floor'] is None:
        return f'none: {fig["floor_reason"]}'
    text = value_text(fig['floor'], fig['unit'])
    return f'{fig["floor_label"]}: {text}' if fig['floor_label'] else text


def _goal_cell(fig):
    if fig['goal'] is None:
        return ''
    return f'{fig["goal"]}: ' + {None: 'n/a', True: 'met', False: '**missed**'}[fig['met']]


def render(name, path=PATH):
    """Return the markdown of table ``name``: a line naming the runs, then the table."""
    from hydro_force_control.text import markdown_table
    results = load(path)
    by_id = figures(results)
    rows, used = [], []
    for fid in table_ids(name, results):
        fig = by_id.get(fid)
        section = fid.split('.', 1)[0]
        if fig is None:
            rows.append([f'`{fid}`', f'not in bench/results.json: run `make bench '
                         f'BENCH={section}`', '', '', '', ''])
            continue
        if section not in used:
            used.append(section)
        measured = value_text(fig['value'], fig['unit'])
        if fig['note']:
            measured += f'; {fig["note"]}'
        ratio = '' if fig['ratio'] is None else f'{fig["ratio"]:.2f}'
        rows.append([fig['name'], measured, _floor_cell(fig), ratio, _goal_cell(fig),
                     f'{fig["load"]:.2f}'])
    runs = []
    for section in used:
        sec = results['sections'][section]
        runs.append(f'`{section}` {sec["date"][:16].replace("T", " ")} (load '
                    f'{sec["load_start"][0]:.2f} at its start)')
    cores = '/'.join(str(c) for c in sorted({results['sections'][s]['cores'] for s in used}))
    head = 'No figures in `bench/results.json` yet: run `make bench`.'
    if used:
        head = (f'Generated from `bench/results.json`: `make bench` sections run on '
                f'{cores} cores, {", ".join(runs)}. Ratio = figure / floor (on the p99 of a '
                'distribution, on the median of the per-call figures); Load = the 1-minute '
                'load average over the measurement.')

    table = markdown_table(['Figure', 'Measured', 'Floor', 'Ratio', 'Goal', 'Load'], rows)
    return head + '\n\n' + table
