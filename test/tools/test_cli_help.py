"""
What a user finds unprompted: ``--help`` names every subcommand, package.xml every launch import.

``experiments`` dispatches ``compare``, ``calibrate`` and ``first-contact`` before its own
parser: its help is the only place a user learns they exist. ``ros2 launch`` of
``sim.launch.py`` imports ``launch`` and ``launch_ros``; rosdep installs only what package.xml
declares.
"""

import ast
import contextlib
import io
from pathlib import Path
import sys
import xml.etree.ElementTree as ElementTree

from hydro_force_control.tools import experiments
import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_experiments_help_names_every_subcommand():
    dispatched = set(experiments.SUBCOMMANDS)
    assert dispatched == {'compare', 'calibrate', 'first-contact', 'identify-goals'}, dispatched
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
        experiments.main(['--help'])
    text = ' '.join(out.getvalue().split())
    for name in dispatched:
        assert f'experiments {name} -h' in text, (name, text)


def test_package_xml_declares_what_the_launch_files_import():
    declared = {e.text for e in ElementTree.parse(ROOT / 'package.xml').getroot()
                if e.tag.endswith('depend')}
    for launch_file in sorted((ROOT / 'launch').glob('*.launch.py')):
        tree = ast.parse(launch_file.read_text())
        imported = {a.name.split('.')[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
                    for a in n.names}
        imported |= {n.module.split('.')[0] for n in ast.walk(tree)
                     if isinstance(n, ast.ImportFrom) and n.module}
        ros_packages = imported - {'hydro_force_control'} - set(sys.stdlib_module_names)
        assert ros_packages, launch_file
        assert ros_packages <= declared, (launch_file.name, ros_packages - declared)
