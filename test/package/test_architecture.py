"""
The dependency rule of the package's layout, held by imports and by the import graph.

Parts, bottom up: the core (modules at the top of the package), ``sim``, ``study``, ``bag``,
``ros`` and ``tools``. Each part may import only the parts listed in :data:`ALLOWED`; there is no
import cycle between modules; the offline parts import with ROS, rosbags and matplotlib absent;
no module looks up the ament index at import time. ``bench/`` (outside the package) stands
above it like ``tools``: it may import any part, and in the package only ``tools.docs`` reaches
it (lazily, for the benchmark tables, which render without ROS).
"""

import ast
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / 'hydro_force_control'
PARTS = ('sim', 'study', 'bag', 'ros', 'tools')

# What each part may import from the package (besides itself). ``bag`` reads the interface
# table and the node parameter declarations (plain data), never the rclpy nodes.
ALLOWED = {
    'core': {'core'},
    'sim': {'core', 'sim'},
    'study': {'core', 'sim', 'study'},
    'bag': {'core', 'sim', 'bag', 'ros.interfaces', 'ros.parameters'},
    'ros': {'core', 'sim', 'ros'},
    'tools': {'core', 'sim', 'study', 'bag', 'ros', 'tools'},
}
BLOCKED_FOR_OFFLINE = ('rclpy', 'rosbags', 'matplotlib', 'ament_index_python', 'launch',
                       'std_msgs', 'sensor_msgs', 'rcl_interfaces', 'mcap')


def modules():
    """Return ``{dotted module name: path}`` of every module of the package."""
    out = {}
    for path in sorted(PACKAGE.rglob('*.py')):
        rel = path.relative_to(ROOT).with_suffix('')
        parts = list(rel.parts)
        if parts[-1] == '__init__':
            parts = parts[:-1]
        out['.'.join(parts)] = path
    return out


def part_of(module):
    """Return the part a dotted module name belongs to (``'ros.interfaces'`` kept apart)."""
    parts = module.split('.')
    if len(parts) < 2 or parts[1] not in PARTS:
        return 'core'
    if parts[1] == 'ros' and len(parts) > 2 and parts[2] in ('interfaces', 'parameters'):
        return f'ros.{parts[2]}'
    return parts[1]


def imports_of(path):
    """Return the package modules ``path`` imports anywhere in it (also inside functions)."""
    found = set()
    known = modules()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module \
                and node.module.startswith('hydro_force_control'):
            # ``from pkg import submodule`` imports the submodule (pkg's __init__ is empty).
            subs = {f'{node.module}.{a.name}' for a in node.names} & set(known)
            found.update(subs or {node.module})
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith('hydro_force_control'))
    return {m for m in found if m in known and m != 'hydro_force_control'}


def test_every_part_imports_only_the_parts_below_it():
    violations = []
    for module, path in modules().items():
        mine = part_of(module)
        allowed = ALLOWED.get(mine, ALLOWED['ros'] if mine.startswith('ros.') else set())
        if mine.startswith('ros.'):
            allowed = {'core', 'sim', 'ros', 'ros.interfaces', 'ros.parameters'}
        for target in imports_of(path):
            theirs = part_of(target)
            ok = theirs in allowed or (theirs.startswith('ros.') and 'ros' in allowed)
            if not ok:
                violations.append(f'{module} ({mine}) imports {target} ({theirs})')
    assert not violations, '\n'.join(violations)


def test_the_rule_checker_sees_a_violation():
    # The checker itself: a core module importing the simulation would be reported.
    assert part_of('hydro_force_control.controller') == 'core'
    assert part_of('hydro_force_control.sim.plant') == 'sim'
    assert 'sim' not in ALLOWED['core'] and 'bag' not in ALLOWED['ros']
    assert 'hydro_force_control.sim.plant' in imports_of(PACKAGE / 'sim' / 'simulation.py')


def test_no_import_cycle_between_modules():
    graph = {m: imports_of(p) - {m} for m, p in modules().items()}
    # A package's __init__ is not an edge target for its own modules (Python loads it first).
    state, cycles = {}, []

    def visit(node, stack):
        state[node] = 'open'
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 'open':
                cycles.append(' -> '.join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = 'done'

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    assert not cycles, '\n'.join(cycles)


_BLOCKER = """
import importlib.abc, sys
BLOCKED = {blocked!r}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in BLOCKED:
            raise ImportError(f'{{name}} is blocked by the test')
        return None
sys.meta_path.insert(0, Block())
"""


def _run_blocked(code, blocked):
    script = _BLOCKER.format(blocked=tuple(blocked)) + code
    return subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)


def test_core_sim_and_study_import_and_run_without_ros_rosbags_or_matplotlib():
    names = sorted(m for m in modules() if part_of(m) in ('core', 'sim', 'study'))
    code = ('import importlib\n'
            f'for name in {names!r}:\n'
            '    importlib.import_module(name)\n'
            'from hydro_force_control import (ActuatorParams, ControllerParams, evaluate,\n'
            '    ForceController, HydraulicPlant, PlantParams, QuasiStaticModel, Scenario,\n'
            '    simulate, TargetProfile, Trace)\n'
            'from dataclasses import replace\n'
            's = replace(Scenario(), duration=3.0)\n'
            'm = evaluate(simulate(s), s)\n'
            'print(len(m) > 0)\n')
    result = _run_blocked(code, BLOCKED_FOR_OFFLINE)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == 'True'


def test_the_blocker_really_blocks():
    result = _run_blocked('import rclpy\n', ('rclpy',))
    assert result.returncode != 0 and 'blocked by the test' in result.stderr


@pytest.mark.parametrize('module', ['hydro_force_control.tools.bringup',
                                    'hydro_force_control.bag',
                                    'hydro_force_control.ros.interfaces',
                                    'hydro_force_control.ros.parameters',
                                    'hydro_force_control.ros.nodegraph'])
def test_tools_and_tables_import_without_rosbags_or_the_ament_index(module):
    result = _run_blocked(f'import {module}\n', ('rosbags', 'mcap', 'ament_index_python'))
    assert result.returncode == 0, result.stderr


def test_every_module_imports_without_an_ament_index_lookup():
    # Importing must not resolve share directories: that is done when a command runs.
    names = sorted(m for m in modules() if part_of(m) != 'tools' and '.nodes' not in m
                   and not m.startswith('hydro_force_control.bag.'))
    code = ('import importlib\n'
            f'for name in {names!r}:\n'
            '    importlib.import_module(name)\n')
    result = _run_blocked(code, ('ament_index_python',))
    assert result.returncode == 0, result.stderr


def _bench_imports(path):
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        found.update(n for n in names if n == 'bench' or n.startswith('bench.'))
    return found


def test_only_the_docs_tool_imports_the_bench():
    users = {m: _bench_imports(p) for m, p in modules().items()}
    users = {m: found for m, found in users.items() if found}
    assert users == {'hydro_force_control.tools.docs': {'bench.results'}}


def test_every_docs_block_renders_without_ros_rosbags_or_matplotlib():
    # make docs --tables / --check read the committed files only: no ROS, rosbags or plots.
    code = ('from hydro_force_control.tools import docs\n'
            'for name, render in docs.blocks().items():\n'
            '    assert render().strip(), name\n'
            'print("rendered")\n')
    result = _run_blocked(code, BLOCKED_FOR_OFFLINE)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == 'rendered'
