"""
Matplotlib for the reports, plots and tools: one place that selects the headless backend.

Imported lazily by the callers (matplotlib is slow to import and only plots need it).
"""


def pyplot():
    """
    Return ``matplotlib.pyplot`` on the non-interactive Agg backend.

    Agg renders to files without a display (robots, CI, ``ros2 run`` over ssh); selecting it
    before pyplot is first used keeps a desktop's default backend from opening windows.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt
