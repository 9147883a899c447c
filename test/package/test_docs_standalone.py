"""
README.md and docs/ stand on their own: no pointers outside the repository, commands that run.

A user of this repository has the README, ``docs/`` and the code, nothing else. The checks:

- **No reference material.** No text cites the notes the project was started from (their paths
  or names: ``design/...``, ``shared/...``, "the design note", ERRATA,
  ``ros2-environment.md``). The package explains itself in ``docs/model.md``,
  ``docs/plant.md`` and ``docs/paper-notes.md``.
- **Every path exists.** Markdown links ``](target)`` resolve relative to the file that holds
  them; paths written as code (inline code and fenced blocks) that start with a top-level entry
  of the repository (``docs/``, ``config/``, ``hydro_force_control/``, ``test/``, ...) resolve
  relative to the repository root (globs must match something; ``file.py::test`` means the
  file); a ``*.py`` path under a package folder (``ros/interfaces.py``) resolves in
  ``hydro_force_control/``. ``make X`` names a Makefile target and ``.venv/bin/X`` a console
  script of setup.py (or the venv's python/pip/pytest/fastdds).
- **Commands run as written in a fresh shell** (no activated venv, no sourced ROS): the system
  Python has none of the dependencies, and the console scripts are not on ``PATH``. So outside
  a Jazzy context no command starts with a bare ``python``/``python3`` and something to run
  (inline code or a line of a fenced shell block; a lone ``python3`` or ``python -m`` only
  names it), and no line of a fenced shell block starts with a bare console script
  (``tune ...``: write ``.venv/bin/tune ...`` here, ``ros2 run hydro_force_control tune`` on
  Jazzy). Each command of a line counts: the line is split at ``&&``, ``||``, ``;`` and ``|``,
  and a ``$`` prompt is ignored. A Jazzy context is a section whose heading mentions Jazzy (up
  to the next heading of the same or a higher level), a fenced block whose preceding text line
  mentions Jazzy, or the lines of a block after a ``# Jazzy`` comment up to the next comment
  line without it. Code blocks in a programming language (``python``, ``yaml``, ...) are code,
  not commands.
"""

import ast
import glob
from pathlib import Path
import re

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / 'hydro_force_control'


def doc_files():
    """Return README.md and every markdown file under docs/, relative to the root."""
    files = [ROOT / 'README.md'] + sorted((ROOT / 'docs').rglob('*.md'))
    return [f.relative_to(ROOT) for f in files]


DOCS = doc_files()

# Names and paths of the project's reference material (never part of the product).
REFERENCE = re.compile(
    r'\.\./shared|shared/|design/|design[ _-]notes?|errata|ros2-environment'
    r'|quasi-static-model\.md|plant-and-experiments\.md|force-controller-paper\.md'
    r'|layout-and-style\.md', re.IGNORECASE)

FENCE = re.compile(r'^(\s*)(```+|~~~+)\s*([\w+-]*)')
HEADING = re.compile(r'^(#{1,6})\s+(.*)')
INLINE_CODE = re.compile(r'(`+)(.+?)\1')
LINK = re.compile(r'\]\(([^)\s]+)(?:\s+"[^"]*")?\)')
SHELL_LANGUAGES = {'', 'bash', 'sh', 'shell', 'console', 'zsh', 'text'}
COMMAND_SEPARATORS = re.compile(r'&&|\|\||;|\|')
PATH_SEPARATORS = re.compile(r'[\s=(),"\'`<>\[\]]+')
VENV_TOOLS = {'python', 'python3', 'pip', 'pytest', 'fastdds'}


def console_scripts():
    """Read the executable names from setup.py's CONSOLE_SCRIPTS without running it."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], 'id', '') == \
                'CONSOLE_SCRIPTS':
            return {s.split('=')[0].strip() for s in ast.literal_eval(node.value)}
    raise AssertionError('setup.py has no CONSOLE_SCRIPTS')


def make_targets():
    """Return the targets of the Makefile (rules and .PHONY names)."""
    text = (ROOT / 'Makefile').read_text()
    targets = set()
    for line in text.splitlines():
        m = re.match(r'^([A-Za-z0-9_.\- ]+):(?!=)', line)
        if m:
            targets.update(m.group(1).split())
    return targets


class Line:
    """One line of a markdown file with its context."""

    def __init__(self, number, text, block, jazzy):
        self.number = number      # 1-based line number
        self.text = text
        self.block = block        # None outside a fenced block, else its language ('' if none)
        self.jazzy = jazzy        # inside a Jazzy context (see the module docstring)


def parse(text):
    """Split markdown text into lines tagged with fenced-block language and Jazzy context."""
    out = []
    sections = []            # stack of (level, is_jazzy)
    block = None
    block_jazzy = comment_jazzy = False
    previous_text = ''
    fence_marker = ''
    for number, line in enumerate(text.splitlines(), 1):
        fence = FENCE.match(line)
        if block is None:
            if fence:
                block = fence.group(3).lower()
                fence_marker = fence.group(2)
                block_jazzy = 'jazzy' in previous_text.lower()
                comment_jazzy = False
                continue
            heading = HEADING.match(line)
            if heading:
                level = len(heading.group(1))
                while sections and sections[-1][0] >= level:
                    sections.pop()
                sections.append((level, 'jazzy' in heading.group(2).lower()))
            if line.strip():
                previous_text = line
            out.append(Line(number, line, None, any(j for _, j in sections)))
            continue
        if fence and fence.group(2).startswith(fence_marker) and not fence.group(3):
            block = None
            previous_text = ''
            continue
        stripped = line.strip()
        if stripped.startswith('#'):
            comment_jazzy = 'jazzy' in stripped.lower()
        jazzy = any(j for _, j in sections) or block_jazzy or comment_jazzy
        out.append(Line(number, line, block, jazzy))
    return out


def commands(text):
    """Split a shell line into its commands, without a leading ``$`` prompt."""
    result = []
    for part in COMMAND_SEPARATORS.split(text):
        part = part.strip()
        if part.startswith('$ '):
            part = part[2:].strip()
        if part and not part.startswith('#'):
            result.append(part)
    return result


def first_word(command):
    """Return the program of a command (after ``VAR=value`` assignments)."""
    for word in command.split():
        if not re.match(r'^[A-Za-z_][A-Za-z0-9_]*=', word):
            return word
    return ''


def is_bare_python(word):
    """Tell whether a program is ``python``, ``python3`` or ``python3.11`` (found on PATH)."""
    return re.fullmatch(r'python(\d+(\.\d+)?)?', word) is not None


TOP_LEVEL = {p.name for p in ROOT.iterdir() if not p.name.startswith('.')} - {
    'build', 'install', 'log', 'out'}
SUBPACKAGES = {p.name for p in PACKAGE.iterdir() if p.is_dir() and not p.name.startswith('_')}


def path_problem(token):
    """Return why a code token that names a repository path does not exist, else None."""
    token = token.split('::')[0].rstrip('.,;:')
    if not token or '://' in token or token.startswith(('/', '~', '$', '-')):
        return None
    head = token.split('/')[0]
    if '/' in token and head in TOP_LEVEL:
        candidate = ROOT / token
    elif '/' in token and head in SUBPACKAGES and token.endswith('.py'):
        candidate = PACKAGE / token
    else:
        return None
    if any(ch in token for ch in '*?[') and glob.glob(str(candidate)):
        return None
    if candidate.exists():
        return None
    return f'{token!r} does not exist in the repository'


def inline_spans(line):
    """Return the inline code spans of a prose line."""
    if line.block is not None:
        return []
    return [span.strip() for _, span in INLINE_CODE.findall(line.text)]


def code_texts(line):
    """Return what a line writes as code: its inline spans, or the line of a shell block."""
    if line.block is None:
        return inline_spans(line)
    return [line.text] if line.block in SHELL_LANGUAGES else []


# ---------------------------------------------------------------- the checks
def reference_problems(name, text):
    """Every mention of the reference material, as ``name:line: ...`` strings."""
    problems = []
    for number, line in enumerate(text.splitlines(), 1):
        for m in REFERENCE.finditer(line):
            problems.append(f'{name}:{number}: cites the reference material ({m.group(0)!r}): '
                            f'{line.strip()[:80]}')
    return problems


def link_problems(name, text, base):
    """Markdown links (outside code blocks) whose relative target is missing under ``base``."""
    problems = []
    for line in parse(text):
        if line.block is not None:
            continue
        for target in LINK.findall(line.text):
            target = target.split('#')[0]
            if not target or re.match(r'^[a-z][a-z0-9+.-]*:', target):
                continue
            if not (base / target).exists():
                problems.append(f'{name}:{line.number}: link target {target!r} does not exist')
    return problems


def path_problems(name, text):
    """Missing repository paths, make targets and venv scripts written as code."""
    problems = []
    scripts = console_scripts() | VENV_TOOLS
    targets = make_targets()
    for line in parse(text):
        for code in code_texts(line):
            for token in (t for t in PATH_SEPARATORS.split(code) if t):
                problem = path_problem(token)
                if problem:
                    problems.append(f'{name}:{line.number}: {problem}')
                if token.startswith('.venv/bin/') and token[len('.venv/bin/'):] not in scripts:
                    problems.append(f'{name}:{line.number}: {token!r} is not a console script '
                                    'of setup.py')
            for command in commands(code):
                words = command.split()
                if words[:1] == ['make'] and len(words) > 1 and not words[1].startswith('-') \
                        and words[1] not in targets:
                    problems.append(f'{name}:{line.number}: make target {words[1]!r} is not '
                                    'in the Makefile')
    return problems


def command_problems(name, text):
    """Commands that fail in a fresh shell: bare python (outside Jazzy), bare console scripts."""
    problems = []
    scripts = console_scripts()
    for line in parse(text):
        for code in code_texts(line):
            for command in commands(code):
                word = first_word(command)
                # `python3` or `python -m` alone names the interpreter, runs nothing.
                args = command.split()[1:]
                runs = bool(args) and (args[0] != '-m' or len(args) > 1)
                if is_bare_python(word) and runs and not line.jazzy:
                    problems.append(
                        f'{name}:{line.number}: bare {word!r} (the system Python lacks the '
                        f'dependencies; use .venv/bin/python or a make target): {command[:70]}')
                elif line.block is not None and word in scripts:
                    problems.append(
                        f'{name}:{line.number}: bare console script {word!r} (not on PATH; '
                        f'.venv/bin/{word} here, ros2 run hydro_force_control {word} on Jazzy)'
                        f': {command[:60]}')
    return problems


def read(path):
    """Return the text of a repository file given relative to the root."""
    return (ROOT / path).read_text()


@pytest.mark.parametrize('path', DOCS, ids=str)
def test_no_reference_to_material_outside_the_repository(path):
    problems = reference_problems(path, read(path))
    assert not problems, '\n'.join(problems)


@pytest.mark.parametrize('path', DOCS, ids=str)
def test_every_linked_file_exists(path):
    problems = link_problems(path, read(path), (ROOT / path).parent)
    assert not problems, '\n'.join(problems)


@pytest.mark.parametrize('path', DOCS, ids=str)
def test_every_path_target_and_script_named_as_code_exists(path):
    problems = path_problems(path, read(path))
    assert not problems, '\n'.join(problems)


@pytest.mark.parametrize('path', DOCS, ids=str)
def test_commands_work_in_a_fresh_shell(path):
    problems = command_problems(path, read(path))
    assert not problems, '\n'.join(problems)


def test_the_package_explains_its_model_plant_and_paper_corrections():
    for name in ('model.md', 'plant.md', 'paper-notes.md'):
        assert Path('docs', name) in DOCS, name


# ---------------------------------------------------------------- the rules themselves
SAMPLE = """# Sample
See `design/quasi-static-model.md` and ERRATA 1; the design note says so.
Run `python -m hydro_force_control.tools.tune` or `.venv/bin/tune` or `make nosuch`; `python -m`.
Paths: `config/controller.yaml`, `config/nosuch.yaml`, `ros/interfaces.py`, `.venv/bin/nosuch`,
`ros/nosuch.py`, `test/core/test_hydraulics.py::test_x`, `config/scenarios/*.yaml`, `make test`.
[ok](docs/ros.md) [bad](docs/nosuch.md) [web](https://example.org/x) [anchor](#sample)
```bash
tune --deadtime 0.3
.venv/bin/tune --deadtime 0.3 && python3 -m bench
# Jazzy
python3 -m hydro_force_control.tools.tune
# here
python3 -m hydro_force_control.tools.tune --out docs/nosuch
```
```python
python = 3
```
## On a Jazzy install
Run `python3 -m hydro_force_control.tools.tune`.
```bash
python3 -m hydro_force_control.tools.tune
bag info run1
```
### Still Jazzy
`python3 -m bench`
## Elsewhere
`python3 -m bench`
"""


def test_the_rules_flag_what_they_are_for_and_pass_the_accepted_forms():
    refs = reference_problems('s', SAMPLE)
    assert [r.split("'")[1] for r in refs] == [
        'design/', 'quasi-static-model.md', 'ERRATA', 'design note'], refs
    links = link_problems('s', SAMPLE, ROOT)
    assert [r.split("'")[1] for r in links] == ['docs/nosuch.md'], links
    paths = path_problems('s', SAMPLE)
    assert [r.split("'")[1] for r in paths] == [
        'nosuch', 'config/nosuch.yaml', '.venv/bin/nosuch', 'ros/nosuch.py', 'docs/nosuch'], paths
    flagged = [int(p.split(':')[1]) for p in command_problems('s', SAMPLE)]
    # 3: inline python -m; 8: bare console script; 9: python3 after &&; 13: python3 after the
    # Jazzy comment block ended ('# here'); 22: a bare console script is wrong on Jazzy too;
    # 27: inline python3 outside the Jazzy section.
    assert flagged == [3, 8, 9, 13, 22, 27], command_problems('s', SAMPLE)
