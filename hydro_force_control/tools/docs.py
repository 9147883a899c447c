"""
Regenerate every generated value and block of README.md and docs/*.md: the only writer of them.

``python -m hydro_force_control.tools.docs`` (``make docs``) runs every study of
``study.results.STUDIES`` once (E0-E5 on ``paper_lab`` and ``ideal``, the comparison, the
first-contact study, the identification goals, ``tune``, the calibration's reruns; about 6 min
on two idle cores), writes each one's named results to ``docs/results/<study>.json``, and
rewrites every marker (``study.markers``) from those files, the code's declarations (parameter
and topic tables) and ``bench/results.json`` (benchmark tables).

``--study NAME`` (repeatable) recomputes those studies only; ``--tables`` runs no study and
rewrites the text from the committed files (seconds); ``--check`` runs no study, writes nothing
and lists every marker whose text differs from what the committed files give (exit 1).
Whether the committed results are still what the studies compute is ``make docs-check``.
"""

import argparse
from pathlib import Path
import sys

from hydro_force_control.study import markers, results

ROOT = Path(__file__).resolve().parents[2]


def doc_files(root=None):
    """Return README.md and the markdown pages directly under docs/ (relative paths)."""
    root = Path(ROOT if root is None else root)
    return ['README.md'] + sorted(f'docs/{p.name}' for p in (root / 'docs').glob('*.md'))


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


def _campaign():
    # The fault campaign's last run (`make faults` writes docs/results/faults.json).
    from hydro_force_control.text import markdown_table
    values = results.load('faults', ROOT)
    text = markdown_table(('Category', 'Cases tried', 'Tests', 'Held', 'Not held'),
                          values['cases'])
    if values['bench']:
        text += ('\n\nMeasured by `.venv/bin/python -m bench faults` in the same run (real '
                 "node processes; figures vary with the machine's load):\n\n```output\n"
                 + values['bench'] + '\n```')
    return text


def blocks():
    """
    Return ``{block name: render()}`` of every block a marker may name.

    The code's tables (``params``, ``topics``), the benchmark tables, the fault campaign's
    table (``campaign``, from ``docs/results/faults.json``, written by ``make faults``) and
    the blocks each study module declares in ``DOC_BLOCKS = {name: (study, render(values))}``,
    rendered from that study's committed ``{key: value}``.
    """
    import importlib
    out = {'params': _parameters, 'topics': _topics, 'campaign': _campaign}
    # bench/ is the source checkout's, beside this package.
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from bench.results import TABLES
    out.update({name: _benchmarks(name) for name in TABLES})
    for module in sorted({s.module for s in results.STUDIES.values()}):
        declared = getattr(importlib.import_module(module), 'DOC_BLOCKS', {})
        for name, (study, render) in declared.items():
            if name in out:
                raise ValueError(f'block {name!r} is declared twice')
            out[name] = _study_block(study, render)
    return out


def _study_block(study, render):
    def block():
        return render(results.load(study, ROOT))
    return block


class Texts:
    """Resolves markers against the committed files, loading each study's JSON once."""

    def __init__(self):
        """Start with nothing loaded."""
        self.values, self.blocks = {}, blocks()

    def value(self, study, name):
        """Return committed value ``name`` of ``study``; raise ``ValueError`` when unknown."""
        if study not in results.STUDIES:
            raise ValueError(f'{study!r} is no study ({", ".join(results.STUDIES)})')
        if study not in self.values:
            self.values[study] = results.load(study, ROOT)
        if name not in self.values[study]:
            raise ValueError(f'docs/results/{study}.json has no value {name!r}')
        return self.values[study][name]

    def __call__(self, marker):
        """Return the text marker ``marker`` must hold."""
        if marker.is_block:
            if marker.key not in self.blocks:
                raise ValueError(f'{marker.key!r} is no block ({", ".join(sorted(self.blocks))})')
            return self.blocks[marker.key]()
        return markers.format_value(self.value(marker.study, marker.name), marker.spec)


def text_problems(root=None):
    """Return ``(stale, errors)`` of every doc file: marker texts that differ, bad markers."""
    texts = Texts()
    stale, errors = [], []
    for rel in doc_files(root):
        text = (Path(ROOT if root is None else root) / rel).read_text()
        errors += [f'{rel}: {e}' for e in markers.errors(text)]
        for m in markers.parse(text):
            try:
                want = texts(m)
            except ValueError as e:
                errors.append(f'{rel}:{m.line}: {m.key}: {e}')
                continue
            if (want.strip('\n') if m.is_block else want) != m.text.strip('\n'):
                stale.append(f'{rel}:{m.line} ({m.key}: {_short(m.text)} -> {_short(want)})')
    return stale, errors


def _short(text, n=60):
    text = ' '.join(text.split())
    return repr(text if len(text) <= n else text[:n - 3] + '...')


def rewrite_texts(root=None):
    """
    Rewrite every doc file's markers from the committed files; return the files changed.

    A marker that names no known value or block keeps its text; :func:`text_problems` names it.
    """
    texts, changed = Texts(), []

    def resolve(marker):
        # A marker that cannot be resolved keeps its text (text_problems() reports it).
        try:
            return texts(marker)
        except ValueError:
            return marker.text

    for rel in doc_files(root):
        path = Path(ROOT if root is None else root) / rel
        old = path.read_text()
        new = markers.rewrite(old, resolve)
        if new != old:
            path.write_text(new)
            changed.append(rel)
    return changed


def compute(names, jobs):
    """Run the studies ``names`` and write their ``docs/results/<study>.json``."""
    for name in names:
        print(f'docs: running {results.STUDIES[name].command} ...', file=sys.stderr, flush=True)
        data = results.fresh_data(name, jobs)
        path = results.path_of(name, ROOT)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(results.dumps(data))


def main(argv=None):
    """Recompute (or ``--check``) the results and the generated text; return an exit code."""
    parser = argparse.ArgumentParser(prog='docs', description=__doc__.strip().splitlines()[0])
    parser.add_argument('--check', action='store_true',
                        help='run no study, write nothing: list the stale markers (exit 1)')
    parser.add_argument('--tables', action='store_true',
                        help='run no study: rewrite the text from the committed files')
    parser.add_argument('--study', action='append', choices=sorted(results.STUDIES),
                        help='recompute only this study (repeatable)')
    parser.add_argument('--jobs', type=int, default=2,
                        help='worker processes of the studies (default: 2)')
    args = parser.parse_args(argv)
    if args.jobs < 1:
        print(f'docs: error: --jobs must be >= 1, got {args.jobs}', file=sys.stderr)
        return 2
    if args.check and (args.tables or args.study):
        print('docs: error: --check runs nothing; it takes no --tables or --study',
              file=sys.stderr)
        return 2
    if not (args.check or args.tables):
        compute(args.study or list(results.STUDIES), args.jobs)
    stale, errors = text_problems()
    for line in errors:
        print(f'docs: error: {line}', file=sys.stderr)
    if errors and args.check:
        return 2
    if args.check:
        if stale:
            print('out of date (run `make docs`, or `make docs-check` to see whether the '
                  'committed results are current):\n  ' + '\n  '.join(stale))
        return 1 if stale else 0
    changed = rewrite_texts()
    if changed:
        print('rewrote: ' + ', '.join(changed))
    return 2 if errors else 0


if __name__ == '__main__':
    sys.exit(main())
