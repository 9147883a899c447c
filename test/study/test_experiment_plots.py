"""
The experiment figures as matplotlib objects, built from short synthetic traces (fast).

Each experiment file's scenarios are real (``config/scenarios``); the traces are made up so
that what the figure must show is known: the motion onset, force ranges that differ between
columns, a chirp answered with a known lag and gain.
"""

from hydro_force_control.plotting import pyplot
from hydro_force_control.sim.simulation import Trace, TRACE_FIELDS
from hydro_force_control.study.experiment_plots import (chirp_zoom_windows, experiment_figure,
                                                        plot_experiment)
from hydro_force_control.study.experiments import (CHIRP_FREQUENCIES, experiment_path,
                                                   load_experiment, RunResult)
from hydro_force_control.study.metrics import evaluate
import numpy as np
import pytest

T = 0.01


def make_trace(t, **arrays):
    n = len(t)
    fields = {name: np.zeros(n) for name in TRACE_FIELDS}
    fields.update(in_contact=np.ones(n, bool), at_relief=np.zeros(n, bool),
                  active=np.ones(n, bool), limited=np.zeros(n, np.int8))
    fields.update(t=t, **{k: np.asarray(v, float) for k, v in arrays.items()})
    return Trace(**fields)


def result(label, scenario, trace):
    return RunResult(label, scenario, trace, evaluate(trace, scenario), 0.0)


@pytest.fixture
def figure():
    plt = pyplot()
    made = []

    def build(experiment, results):
        fig = experiment_figure(experiment, results)
        made.append(fig)
        fig.canvas.draw()
        return fig
    yield build
    for fig in made:
        plt.close(fig)


def lines_labelled(fig, label):
    return [(ax, line) for ax in fig.axes for line in ax.get_lines()
            if line.get_label() == label]


def lines_labelled_in(ax, label):
    return [line for line in ax.get_lines() if line.get_label() == label]


# ---------------------------------------------------------------- E0
def onset_results(onset=0.23):
    experiment = load_experiment(experiment_path('E0'))
    results = []
    for label, scenario in experiment.runs:
        t = np.arange(100) * T
        level = scenario.command(0.25)
        u = np.array([scenario.command(x) for x in t])
        # The rod moves 1 mm in the commanded direction from ``onset`` on.
        position = 0.1 + np.where(t >= onset - 1e-9, 1e-3 * np.sign(level), 0.0)
        results.append(result(label, scenario, make_trace(t, u_cmd=u, position=position)))
    return experiment, results


def test_e0_onset_line_has_a_legend_entry_with_its_time(figure):
    experiment, results = onset_results(onset=0.23)
    assert [r.metrics['onset_delays'] for r in results] == [pytest.approx([0.03])] * 2
    fig = figure(experiment, results)
    onsets = lines_labelled(fig, 'motion onset 0.230 s (+30 ms)')
    assert len(onsets) == 2                       # one per run, each at the onset
    for ax, line in onsets:
        assert line.get_xdata()[0] == pytest.approx(0.23)
        legend = ax.get_legend()
        assert legend is not None
        texts = [text.get_text() for text in legend.get_texts()]
        assert 'motion onset 0.230 s (+30 ms)' in texts
        assert 'command step 0.20 s' in texts
        assert ax.get_ylabel() == 'velocity (mm/s)' and ax.get_xlabel() == 't (s)'


# ---------------------------------------------------------------- E1-E4
def steps_results(exp_id):
    # Column i answers its target with gain 1 + i: the force ranges differ column by column.
    experiment = load_experiment(experiment_path(exp_id))
    results = []
    for i, (label, scenario) in enumerate(experiment.runs):
        t = np.arange(int(round(scenario.duration / T))) * T
        f_d = np.array([scenario.target(x) for x in t])
        trace = make_trace(t, f_d=f_d, f=(1.0 + i) * f_d, position=0.1 + (1.0 + i) * 1e-6 * f_d)
        results.append(result(label, scenario, trace))
    return experiment, results


def grid(fig):
    # The axes of a subplot grid as rows of columns (twin axes left out).
    axes = [ax for ax in fig.axes if ax.get_subplotspec() is not None]
    rows = sorted({ax.get_subplotspec().rowspan.start for ax in axes})
    return [sorted((ax for ax in axes if ax.get_subplotspec().rowspan.start == row),
                   key=lambda ax: ax.get_subplotspec().colspan.start) for row in rows]


@pytest.mark.parametrize('exp_id', ['E1', 'E2', 'E3'])
def test_steps_force_axes_share_one_scale_across_the_columns(figure, exp_id):
    experiment, results = steps_results(exp_id)
    fig = figure(experiment, results)
    rows = grid(fig)
    assert len(rows) == 4 and all(len(row) == len(results) for row in rows)
    force, _, velocity, energy = rows
    top = max(float(np.max(r.trace.f)) for r in results)
    for row in (force, velocity, energy):
        assert len({ax.get_ylim() for ax in row}) == 1
    # The first column carries the labels of the shared scale.
    assert [ax.get_ylabel() for ax in force] == ['force (N)'] + [''] * (len(force) - 1)
    # The one scale shows the largest force of any column (in every column).
    assert force[0].get_ylim()[1] >= top
    # Runs of the same length share the time axis too.
    assert len({ax.get_xlim() for row in rows for ax in row}) == 1


def test_e4_overlay_legend_sits_above_the_curves_not_on_them(figure):
    experiment, results = steps_results('E4')
    fig = figure(experiment, results)
    force = grid(fig)[0]
    assert len(force) == 2                        # one column per deadtime
    for ax in force:
        legend = ax.get_legend()
        box, frame = legend.get_window_extent(), ax.get_window_extent()
        assert box.y0 >= frame.y1 - 1.0, (box, frame)
        # Seven runs and f_d per column, labelled by what differs between them.
        texts = [text.get_text() for text in legend.get_texts()]
        assert len(texts) == 8 and texts[-1] == 'f_d'
        assert all(text.startswith('est=') for text in texts[:-1]), texts
        assert legend.get_title().get_text().startswith('T_d = ')
    assert len({ax.get_ylim() for ax in force}) == 1


# ---------------------------------------------------------------- E5
def chirp_results(lag=0.2, gain=0.5):
    # Run (a) tracks exactly; run (b) answers with ``gain`` about the offset, ``lag`` s late.
    experiment = load_experiment(experiment_path('E5'))
    results = []
    for i, (label, scenario) in enumerate(experiment.runs):
        target = scenario.target
        t = np.arange(int(round(scenario.duration / T))) * T
        f_d = np.array([target(x) for x in t])
        late = np.interp(t - lag, t, f_d)
        f = f_d if i == 0 else target.offset + gain * (late - target.offset)
        results.append(result(label, scenario, make_trace(t, f_d=f_d, f=f)))
    return experiment, results


def test_e5_zoom_windows_are_two_periods_at_the_tables_frequencies():
    target = load_experiment(experiment_path('E5')).runs[0][1].target
    windows = chirp_zoom_windows(target)
    assert [round(freq, 3) for freq, _, _ in windows] == list(CHIRP_FREQUENCIES)
    spans = [t1 - t0 for _, t0, t1 in windows]
    assert spans == pytest.approx([8.0 + 7.9, 4.0 + 3.9, 2.6 + 2.5])
    assert windows[0][1] == pytest.approx(target.start)
    assert windows[-1][2] == pytest.approx(target.end)


def test_e5_shows_envelope_and_zoomed_cycles_instead_of_a_solid_band(figure):
    experiment, results = chirp_results()
    fig = figure(experiment, results)
    target = results[0].scenario.target
    # No panel draws the whole run sample by sample (300 s of chirp is a solid band): every
    # line shows at most a few periods of samples within its axes' time span.
    for ax in fig.axes:
        lo, hi = ax.get_xlim()
        for line in ax.get_lines():
            x = np.asarray(line.get_xdata(), float)
            assert np.count_nonzero((x >= lo) & (x <= hi)) <= 2000, (ax.get_title(), line)
    for col, r in enumerate(results):
        zooms = {}
        for ax in fig.axes:
            if ax.get_subplotspec().colspan.start != col:
                continue
            for freq in CHIRP_FREQUENCIES:
                if ax.get_title().startswith(f'{freq:g} Hz') and lines_labelled_in(ax, 'f'):
                    zooms[freq] = ax
        assert sorted(zooms) == list(CHIRP_FREQUENCIES)
        for freq, ax in zooms.items():
            lo, hi = ax.get_xlim()
            i = int(np.argmin([abs(1.0 / p - freq) for p in target.cycle_periods]))
            start, period = target.cycle_starts[i], target.cycle_periods[i]
            # A few seconds: between one and three periods, holding the whole cycle at freq.
            assert period <= hi - lo <= 3.0 * period
            assert lo <= start + 1e-6 and start + period <= hi + 1e-6
            f_d = lines_labelled_in(ax, 'f_d')[0].get_ydata()
            assert np.ptp(f_d) == pytest.approx(2.0 * target.amplitude, rel=1e-3)
            fit = min(r.metrics['chirp'], key=lambda c: abs(c['frequency'] - freq))
            assert f"gain {fit['gain']:.2f}" in ax.get_title()
        # The envelope: the band of f per cycle, and f_d's min and max.
        envelope = [ax for ax in fig.axes if ax.get_subplotspec().colspan.start == col
                    and ax.get_title().endswith('force envelope')]
        assert len(envelope) == 1
        (ax,) = envelope
        assert ax.get_xlim() == pytest.approx((0.0, r.trace.t[-1]))
        peaks = [line.get_ydata() for line in ax.get_lines()]
        assert np.max(peaks) == pytest.approx(target.offset + target.amplitude, rel=1e-3)
        assert np.min(peaks) == pytest.approx(target.offset - target.amplitude, rel=1e-3)
        # The gain and phase per cycle are still there.
        bode = [ax for ax in fig.axes if ax.get_subplotspec().colspan.start == col
                and ax.get_xlabel() == 'frequency (Hz)']
        assert len(bode) == 1
        gains = lines_labelled_in(bode[0], 'gain |F|/|F_d|')[0].get_ydata()
        assert gains == pytest.approx([c['gain'] for c in r.metrics['chirp']])
    # (b) is drawn at half the gain: its zoomed f swings half as far (same scale as (a)).
    forces = [ax for ax in fig.axes if lines_labelled_in(ax, 'f_d') or ax.collections]
    assert len({ax.get_ylim() for ax in forces}) == 1
    assert results[1].metrics['chirp'][0]['gain'] == pytest.approx(0.5, abs=0.01)


def test_plot_experiment_writes_a_png_and_closes_its_figure(tmp_path):
    plt = pyplot()
    experiment, results = onset_results()
    before = plt.get_fignums()
    plot_experiment(experiment, results, tmp_path / 'E0.png')
    assert (tmp_path / 'E0.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert plt.get_fignums() == before
