"""
The first-contact study: the first impact, the approach cost and the online estimates.

``python -m hydro_force_control.tools.experiments first-contact --out DIR [--quick]
[--preset NAME]`` (``tools.first_contact``) runs every controller of
``config/first_contact.yaml`` on ``T_d x environment x first target x approach gap``, and the
recommended controller (the first-contact guard with both estimates) again with wrong priors,
and writes ``DIR/report.md`` (every table), ``DIR/metrics.csv`` (one row per run), the PNG
plots and ``DIR/results.json`` (the named results, ``study.results``).

The study is split at its seams: ``first_contact_runs`` (the cases, the scenarios, the metrics
of one run), ``first_contact_goals`` (the named results and the goals of docs/first-contact.md,
judged from those numbers; nothing is tuned per case) and ``first_contact_report`` (tables,
plots, report). This module is the study's entry point for ``study.results.STUDIES`` and
``tools.docs``: :func:`doc_run`, ``summary`` and :data:`DOC_BLOCKS`.
"""

from pathlib import Path
import time

from hydro_force_control.sim.plant import PRESETS
from hydro_force_control.study import results as results_io
from hydro_force_control.study.first_contact_goals import plain, summary
from hydro_force_control.study.first_contact_report import (summary_block, write_metrics,
                                                            write_plots, write_report)
from hydro_force_control.study.first_contact_runs import (build_cases, CONFIG_PATH, load_config,
                                                          run_cases)
from hydro_force_control.text import one_of

__all__ = ['doc_run', 'summary', 'study', 'DOC_BLOCKS']

#: The name of the study in ``study.results.STUDIES`` (docs/results/first_contact.json).
NAME = 'first_contact'


def doc_run(jobs=2, quick=False, config_path=CONFIG_PATH, preset=None, progress=None):
    """
    Run the study and return ``(runs, config)``; no file is written.

    With the defaults this is ``experiments first-contact`` (288 runs); ``quick`` is its
    ``--quick`` set, ``preset`` replaces the plant preset of the study file
    (``sim.plant.PRESETS``), ``progress(done, total, case, result)`` is called as runs finish.
    """
    config = load_config(config_path, quick=quick)
    if preset is not None:
        if preset not in PRESETS:
            raise ValueError(f'unknown preset {preset!r}; choose {one_of(PRESETS)}')
        config['preset'] = preset
    runs = run_cases(build_cases(config), config, jobs=jobs, progress=progress)
    return runs, config


def study(out_dir, quick=False, jobs=2, config_path=CONFIG_PATH, progress=None, preset=None):
    """
    Run the study and write report, plots, CSV and ``results.json`` into ``out_dir``.

    Return ``(runs, config, values)``, ``values`` the named results as ``{key: value}``.
    """
    t0 = time.perf_counter()
    runs, config = doc_run(jobs, quick=quick, config_path=config_path, preset=preset,
                           progress=progress)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    named = summary((runs, config))
    results_io.write(out / 'results.json', NAME, named)
    values = plain(named)       # what results.json holds, so the report reads as the docs
    plots = write_plots(out, runs, config)
    write_report(out, values, time.perf_counter() - t0, plots)
    write_metrics(out, runs)
    return runs, config, values


#: The blocks of docs/first-contact.md rendered from this study's results (``tools.docs``).
DOC_BLOCKS = {'first-contact-summary': (NAME, summary_block)}
