"""
Regenerate the generated sections of the README and docs/ from the code's declarations.

``python -m hydro_force_control.tools.docs`` (``make docs``) rewrites every block between a
``<!-- NAME:start -->`` and ``<!-- NAME:end -->`` marker pair listed in :data:`SECTIONS`;
``--check`` only reports (exit 1) which ones differ. The tests check the same blocks.
"""

import argparse
from pathlib import Path
import sys

ROOT = Path(__file__).resolve().parents[2]


def _parameters():
    from hydro_force_control.ros.parameters import render_parameter_tables
    return render_parameter_tables()


def _topics():
    from hydro_force_control.ros.interfaces import render_topic_table
    return render_topic_table()


def _benchmarks(name):
    # The tables of bench/results.json (the last `make bench` run); bench/ is the source
    # checkout's, beside this package, and imports no ROS.
    def render():
        if str(ROOT) not in sys.path:
            sys.path.insert(0, str(ROOT))
        from bench.results import render as render_table
        return render_table(name)
    return render


#: (file relative to the repository, marker name, renderer)
SECTIONS = (
    ('README.md', 'params', _parameters),
    ('docs/ros.md', 'topics', _topics),
    ('README.md', 'bench', _benchmarks('bench')),
    ('docs/ros.md', 'bench-ros', _benchmarks('bench-ros')),
    ('docs/ros.md', 'bench-lockstep', _benchmarks('bench-lockstep')),
    ('docs/bags.md', 'bench-bag', _benchmarks('bench-bag')),
)


def section(text, name):
    """Return the block of ``text`` between the ``name`` markers (stripped)."""
    a, b = f'<!-- {name}:start -->', f'<!-- {name}:end -->'
    return text[text.index(a) + len(a):text.index(b)].strip()


def replace_section(text, name, body):
    """Return ``text`` with the block between the ``name`` markers replaced by ``body``."""
    a, b = f'<!-- {name}:start -->', f'<!-- {name}:end -->'
    return text[:text.index(a) + len(a)] + '\n' + body.strip() + '\n' + text[text.index(b):]


def main(argv=None):
    """Rewrite (or ``--check``) the generated sections; return an exit code."""
    parser = argparse.ArgumentParser(prog='docs', description=__doc__.strip().splitlines()[0])
    parser.add_argument('--check', action='store_true', help='report differences, write nothing')
    args = parser.parse_args(argv)
    stale = []
    for rel, name, render in SECTIONS:
        path = ROOT / rel
        text = path.read_text()
        body = render()
        if section(text, name) != body.strip():
            stale.append(f'{rel} ({name})')
            if not args.check:
                path.write_text(replace_section(text, name, body))
    if stale:
        print(('out of date: ' if args.check else 'rewrote: ') + ', '.join(stale))
    return 1 if stale and args.check else 0


if __name__ == '__main__':
    sys.exit(main())
