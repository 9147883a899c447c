"""
The ``ros2 run`` layout: ``colcon build`` installs every executable and the share files.

The package is built from a copy of the working tree in a temporary workspace (so the tree gets
no build/, install/ or egg-info), then the installed prefix is inspected the way ``ros2 run``
and ``ros2 launch`` look things up: ``<prefix>/lib/<pkg>/<exe>`` and
``ament_index_python.get_package_share_directory``.
"""

import ast
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[2]
PKG = 'hydro_force_control'
VENV_BIN = Path(sys.executable).parent


def console_scripts():
    """Read the executable names from setup.py's CONSOLE_SCRIPTS without running it."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and node.targets[0].id == 'CONSOLE_SCRIPTS':
            return [s.split('=')[0].strip() for s in ast.literal_eval(node.value)]
    raise AssertionError('setup.py has no CONSOLE_SCRIPTS')


@pytest.fixture(scope='module')
def installed(tmp_path_factory):
    if shutil.which('colcon', path=str(VENV_BIN)) is None:
        pytest.fail('colcon is not installed in the venv (see requirements.txt)')
    ws = tmp_path_factory.mktemp('colcon_ws')
    src = ws / 'src' / PKG
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', 'install', 'log', 'out', '__pycache__', '*.egg-info',
        '.pytest_cache'))
    env = os.environ.copy()
    env['PATH'] = f'{VENV_BIN}{os.pathsep}{env.get("PATH", "")}'
    result = subprocess.run(
        [str(VENV_BIN / 'colcon'), 'build', '--base-paths', 'src', '--event-handlers',
         'console_direct-'], cwd=ws, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return ws / 'install' / PKG


def test_every_executable_is_installed_for_ros2_run(installed):
    lib = installed / 'lib' / PKG
    names = console_scripts()
    assert {'controller', 'plant', 'deadtime_relay'} <= set(names)
    for name in names:
        exe = lib / name
        assert exe.is_file(), f'{exe} missing'
        assert os.access(exe, os.X_OK), f'{exe} is not executable'


def test_installed_version_executable_runs(installed):
    site = next((installed / 'lib').glob('python3*/site-packages'))
    env = os.environ.copy()
    env['PYTHONPATH'] = str(site)
    out = subprocess.run([str(installed / 'lib' / PKG / 'version')], env=env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().startswith('hydro_force_control ')


def test_ament_index_finds_share_directory_with_config_and_launch(installed):
    env = os.environ.copy()
    env['AMENT_PREFIX_PATH'] = os.pathsep.join([str(installed), str(VENV_BIN.parent)])
    code = ('from ament_index_python.packages import get_package_share_directory as g; '
            f'print(g("{PKG}"))')
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    share = Path(out.stdout.strip())
    assert share == installed / 'share' / PKG
    assert (share / 'package.xml').is_file()
    expected = [p.relative_to(ROOT) for p in
                list((ROOT / 'config').rglob('*.yaml')) + list((ROOT / 'launch').glob('*.py'))]
    assert any(str(p).startswith('config/scenarios') for p in expected)
    for rel in expected:
        assert (share / rel).is_file(), f'{rel} not installed'


def test_installed_experiments_command_finds_its_scenario_files(installed, tmp_path):
    # After a plain (non-symlink) build the Python package and config/ live apart; the
    # experiment files must be found through the ament index, not next to the code.
    site = next((installed / 'lib').glob('python3*/site-packages'))
    assert not (site / 'config').exists()
    env = os.environ.copy()
    env['PYTHONPATH'] = str(site)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join([str(installed), str(VENV_BIN.parent)])
    env['MPLBACKEND'] = 'Agg'
    out = subprocess.run([str(installed / 'lib' / PKG / 'experiments'), 'E0', '--out',
                          str(tmp_path)], env=env, capture_output=True, text=True, timeout=120,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    code = ('import hydro_force_control.resources as r; print(r.scenario_dir())')
    where = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                           text=True, timeout=60, cwd=tmp_path)
    assert where.stdout.strip() == str(installed / 'share' / PKG / 'config' / 'scenarios')
    assert (tmp_path / 'report.md').is_file() and (tmp_path / 'E0.png').is_file()
