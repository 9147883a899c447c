"""
Regenerate the generated sections of the README and docs/ and every documented figure.

``python -m hydro_force_control.tools.docs`` (``make docs``) rewrites every block between a
``<!-- NAME:start -->`` and ``<!-- NAME:end -->`` marker pair listed in :data:`SECTIONS` (the
parameter and topic tables, from the code's declarations, in a second) and then every figure
between ``<!-- fig:NAME -->`` and ``<!-- /fig -->`` in README.md and docs/*.md from the studies
that produce it (``study.figures``: the experiments on both presets, the comparison, the
first-contact study, the identification goals and ``tune``; about 6 minutes on two idle cores;
the calibration search's figures are read from its committed log).
``--tables`` does the tables only; ``--check`` only reports (exit 1) which ones differ.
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


def tables(check):
    """Rewrite (or only list, ``check``) the :data:`SECTIONS`; return the stale ones."""
    stale = []
    for rel, name, render in SECTIONS:
        path = ROOT / rel
        text = path.read_text()
        body = render()
        if section(text, name) != body.strip():
            stale.append(f'{rel} ({name})')
            if not check:
                path.write_text(replace_section(text, name, body))
    return stale


# ---------------------------------------------------------------- FIGURES (study.figures)
def figures(check, jobs, values=None):
    """
    Recompute every registered figure (or use ``values``); rewrite or only list the stale ones.

    Returns ``(stale, errors)``: ``file (fig:NAME: old -> new)`` strings and the problems that
    stop the run (malformed markers, markers of no registered figure, figures in no text).
    """
    from hydro_force_control.study import figures as fig
    errors = []
    for rel in fig.doc_files(ROOT):
        errors += [f'{rel}: {e}' for e in fig.marker_errors((ROOT / rel).read_text())]
    used = fig.used_names(ROOT)
    errors += [f'{", ".join(files)}: fig:{name} is no registered figure'
               for name, files in used.items() if name not in fig.FIGURES]
    errors += [f'figure {name} appears in no text' for name in fig.FIGURES if name not in used]
    if errors:
        return [], errors
    if values is None:
        values = fig.compute(jobs=jobs, progress=lambda study: print(
            f'docs: running {fig.STUDIES[study].command} ...', file=sys.stderr, flush=True))
    stale = [f'{rel} (fig:{name}: {old!r} -> {new!r})'
             for rel, name, old, new in fig.differences(values, ROOT)]
    if not check:
        for rel in fig.doc_files(ROOT):
            path = ROOT / rel
            text = path.read_text()
            new = fig.rewrite(text, values)
            if new != text:
                path.write_text(new)
    return stale, []
# ---------------------------------------------------------------- end of FIGURES


def main(argv=None):
    """Rewrite (or ``--check``) the generated sections and figures; return an exit code."""
    parser = argparse.ArgumentParser(prog='docs', description=__doc__.strip().splitlines()[0])
    parser.add_argument('--check', action='store_true', help='report differences, write nothing')
    parser.add_argument('--tables', action='store_true',
                        help='only the parameter and topic tables (fast; no figures)')
    parser.add_argument('--jobs', type=int, default=2,
                        help='worker processes of the studies (default: 2)')
    args = parser.parse_args(argv)
    if args.jobs < 1:
        print(f'docs: error: --jobs must be >= 1, got {args.jobs}', file=sys.stderr)
        return 2
    stale = tables(args.check)
    if not args.tables:
        more, errors = figures(args.check, args.jobs)
        if errors:
            for line in errors:
                print(f'docs: error: {line}', file=sys.stderr)
            return 2
        stale += more
    if stale:
        print(('out of date: ' if args.check else 'rewrote: ') + '\n  '.join([''] + stale))
    return 1 if stale and args.check else 0


if __name__ == '__main__':
    sys.exit(main())
