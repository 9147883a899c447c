"""
The package's commands in README.md and docs/ parse as written, and the files they name load.

A recipe a user copies must not fail on its own arguments: each command of a fenced shell block
that runs ``bringup``, ``tune``, ``bag`` or ``identify`` (``.venv/bin/X`` here,
``ros2 run hydro_force_control X`` on Jazzy; lines joined at a trailing backslash, comments
dropped) is parsed by that tool's own argument parser. A ``bringup --scenario`` that names a
file of the repository loads with its ``--run`` exactly as ``bringup`` loads it (an experiment
file needs ``--run LABEL``), and ``--lockstep`` comes with ``--scenario``. Template lines
(``[--rate 2]``, ``<your file>``) are not commands and are skipped.
"""

import contextlib
import io
from pathlib import Path
import re
import shlex

from hydro_force_control.tools import bag, bringup, identify, tune
import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = [Path('README.md')] + sorted(p.relative_to(ROOT) for p in (ROOT / 'docs').rglob('*.md'))
FENCE = re.compile(r'^\s*(```+|~~~+)\s*([\w+-]*)')
SHELL_LANGUAGES = {'', 'bash', 'sh', 'shell', 'console', 'zsh'}
PARSERS = {'bringup': bringup._parser, 'tune': tune._parser, 'bag': bag._parser,
           'identify': identify._parser}
SEPARATORS = {'&&', '||', ';', '|', '&'}


def shell_lines(text):
    """Yield ``(line number, logical line)`` of the fenced shell blocks (backslash-joined)."""
    block = None
    pending, start = '', 0
    for number, line in enumerate(text.splitlines(), 1):
        fence = FENCE.match(line)
        if fence:
            block = fence.group(2).lower() if block is None else None
            continue
        if block is None or block not in SHELL_LANGUAGES:
            continue
        if not pending:
            start = number
        if line.rstrip().endswith('\\'):
            pending += line.rstrip()[:-1] + ' '
            continue
        yield start, pending + line
        pending = ''


def tool_commands(line):
    """Return ``[(tool, args)]`` of the package tools a shell line runs (templates: none)."""
    try:
        words = shlex.split(line, comments=True)
    except ValueError:
        return []
    if any(w.startswith(('[', '<')) or w.endswith((']', '>')) for w in words):
        return []
    found, command = [], []
    for word in words + [';']:
        if word not in SEPARATORS:
            command.append(word)
            continue
        while command and command[0] == 'nice':
            command = command[3:] if command[1:2] == ['-n'] else command[1:]
        if command[:1] and command[0].startswith('.venv/bin/'):
            name, args = command[0][len('.venv/bin/'):], command[1:]
        elif command[:3] == ['ros2', 'run', 'hydro_force_control']:
            name, args = (command[3] if len(command) > 3 else ''), command[4:]
        else:
            name, args = '', []
        if name in PARSERS:
            found.append((name, args))
        command = []
    return found


def command_problem(name, args):
    """Return why the tool ``name`` refuses ``args`` as the docs write them, else None."""
    stderr = io.StringIO()
    try:
        with contextlib.redirect_stderr(stderr):
            parsed = PARSERS[name]().parse_args(args)
    except SystemExit:
        return stderr.getvalue().strip().splitlines()[-1]
    if name != 'bringup':
        return None
    if parsed.lockstep and not parsed.scenario:
        return '--lockstep needs --scenario'
    if parsed.scenario and (ROOT / parsed.scenario).exists():
        try:
            bringup.load_scenario(ROOT / parsed.scenario, parsed.run)
        except ValueError as e:
            return str(e)
    return None


def problems_of(name, text):
    """Every package command of ``text`` its tool refuses, as ``name:line: ...`` strings."""
    out = []
    for number, line in shell_lines(text):
        for tool, args in tool_commands(line):
            problem = command_problem(tool, args)
            if problem:
                out.append(f'{name}:{number}: {tool} {" ".join(args)[:60]}: {problem}')
    return out


@pytest.mark.parametrize('path', DOCS, ids=str)
def test_every_documented_command_parses_and_its_scenario_loads(path):
    problems = problems_of(path, (ROOT / path).read_text())
    assert not problems, '\n'.join(problems)


def test_the_docs_run_each_tool_somewhere():
    used = set()
    for path in DOCS:
        for _, line in shell_lines((ROOT / path).read_text()):
            used.update(tool for tool, _ in tool_commands(line))
    assert used == set(PARSERS), used


SAMPLE = """```bash
.venv/bin/bringup --scenario config/scenarios/E3.yaml --lockstep --single-process \\
    --record out/x                                   # an experiment file without --run
.venv/bin/bringup --scenario config/scenarios/E3.yaml --run 'Td=0.3' --lockstep
.venv/bin/bringup --scenario config/scenarios/E3.yaml --run 'Td=9'
.venv/bin/bringup --lockstep --duration 5
nice -n 19 .venv/bin/tune --deadtme 0.3 && .venv/bin/bag info run1
ros2 run hydro_force_control identify id_bag       # --out missing
.venv/bin/bag play out/e3bag --clock 1000 [--rate 2]
.venv/bin/experiments --no-such-option
```
```python
bringup --scenario nosuch
```
"""


def test_the_check_flags_what_it_is_for():
    flagged = problems_of('s', SAMPLE)
    assert [int(p.split(':')[1]) for p in flagged] == [2, 5, 6, 7, 8], flagged
    assert 'choose one with --run' in flagged[0]
    assert "has no run 'Td=9'" in flagged[1]
    assert '--deadtme' in flagged[3] and '--out' in flagged[4]
