"""
The first-contact study's named results and its goals.

:func:`summary` turns the runs (``first_contact.doc_run``) into ``{key: Value}``
(``study.results``): the goals' limits, every controller's metrics as lists in the order of
``case_names``, the wrong priors' runs as lists in the same order, and the figures that
docs/first-contact.md quotes. A key names the controller by its label's tag (``eq_36``,
``guard``, ``guard_estimation``, ``smith``, ``proxy_large_b_x``; ``first_contact_runs.tag``)
and a prior by its own (``prior_stiffness_x4``).

:func:`goals` judges the goals from those values alone, so the report, the command's output and
the generated block of docs/first-contact.md (rendered from the committed JSON) say the same.
"""

import math
import statistics

from hydro_force_control.study.first_contact_runs import (
    case_ids, case_name, controllers, DEADTIME_WITHIN, ESTIMATE_TOLERANCE, gap_tag,
    PEAK_LIMIT, prior_name, prior_tag, STEADY_RATIO_LIMIT, STEADY_WINDOW, STIFFNESS_WITHIN,
    T09_RATIO_LIMIT, tag)
from hydro_force_control.study.results import clean, Value

#: The metrics of a run the summary keeps: name -> (unit, scale to the unit, what).
METRICS = {
    'peak_ratio': ('', 1.0, 'peak force over the run / f_d'),
    'contact_losses': ('', 1, 'contact losses'),
    'first_contact': ('s', 1.0, 'first contact, after the step'),
    't_09': ('s', 1.0, 'time to 0.9 f_d, after the step'),
    'settling': ('s', 1.0, 'settling time (null: never settles)'),
    'steady_rms': ('N', 1.0, 'steady RMS error over the last STEADY_WINDOW'),
    'retreat_share': ('%', 100.0, 'approach samples in the retreat branch of (36c)'),
    'k_error': ('%', 100.0, 'final error of K^_r'),
    'k_converged': ('s', 1.0, 'K^_r within the tolerance from then on, after the first contact'),
    'td_error': ('%', 100.0, 'final error of T^_d against T_tot'),
    'td_converged': ('s', 1.0, 'T^_d within the tolerance from then on, after the first motion'),
}
#: Per case, of every controller with the true priors; per case, of every wrong prior.
CASE_METRICS = ('peak_ratio', 'contact_losses', 'first_contact', 't_09', 'settling',
                'steady_rms', 'retreat_share')
PRIOR_METRICS = ('k_error', 'k_converged', 'td_error', 'td_converged', 'peak_ratio',
                 'contact_losses', 'steady_rms')
#: Of a prior on K^_r (T^_d) the estimate that must converge, and in how long.
ESTIMATE_OF = {'stiffness': ('k', STIFFNESS_WITHIN), 'deadtime': ('td', DEADTIME_WITHIN)}


def _scaled(value, scale):
    return value if value is None else value * scale


def _inf(value):
    # A convergence time or a ratio that does not exist (never converged, never reached) is
    # the worst, not a missing sample: it ranks as infinity.
    return value if math.isfinite(value) else math.inf


def _finite(value):
    # What the JSON holds of an infinite value: null.
    return value if math.isfinite(value) else None


def _cases_of(results):
    # The case ids in order, with their runs: {controller: metrics}, {prior: (case, metrics)}.
    ids = case_ids(results)
    runs = {cid: ({}, {}) for cid in ids}
    for c, r in results.values():
        if c.prior is None:
            runs[c.case_id][0][c.controller] = r.metrics
        else:
            runs[c.case_id][1][c.prior] = r.metrics
    return ids, runs


def summary(result):
    """
    Return the named results of the study (``{key: Value}``) from ``(runs, config)``.

    Every controller of the configuration must have run every case (``build_cases`` makes them
    so); a missing run raises ``KeyError``.
    """
    results, config = result
    ids, runs = _cases_of(results)
    ref, rec = config['reference'], config['recommended']
    ctrls = controllers(results)
    priors = list(dict.fromkeys(c.prior for c, _ in results.values() if c.prior is not None))
    out = {}

    def put(key, value, unit='', what=''):
        out[key] = Value(value, unit, what)

    put('preset', config['preset'], '', 'plant preset of the runs')
    put('runs', len(results), '', 'simulated runs')
    put('cases', len(ids), '', 'cases: T_d x environment x first target x gap')
    put('case_names', [case_name(cid) for cid in ids], '', 'the cases, in the order of the lists')
    put('deadtimes', sorted({cid[0] for cid in ids}), 's', 'software deadtimes T_d')
    put('gaps', sorted({cid[3] for cid in ids}), 'm', 'approach gaps')
    put('controllers', ctrls, '', 'controllers, in the order of the tables')
    put('reference', ref, '', 'the controller the time goal compares against')
    put('recommended', rec, '', 'the controller the goals are for (also run with wrong priors)')
    put('priors', [prior_name(p) for p in priors], '', 'the wrong priors of the recommended one')
    put('prior_tags', [prior_tag(p) for p in priors], '', 'their key fragments')
    put('prior_runs', sum(len(runs[cid][1]) for cid in ids), '', 'runs with a wrong prior')
    put('peak_limit', PEAK_LIMIT, '', 'goal: first-impact peak / f_d at most')
    put('t_09_ratio_limit', T09_RATIO_LIMIT, '', 'goal: time to 0.9 f_d / that of the reference')
    put('estimate_tolerance', 100.0 * ESTIMATE_TOLERANCE, '%', 'an estimate within this counts')
    put('stiffness_within', STIFFNESS_WITHIN, 's', 'goal: K^_r within tolerance after contact')
    put('deadtime_within', DEADTIME_WITHIN, 's', 'goal: T^_d within tolerance after motion')
    put('steady_ratio_limit', STEADY_RATIO_LIMIT, '', 'goal: steady error, wrong / true priors')
    put('steady_window', STEADY_WINDOW, 's', 'the steady error is the RMS over the last')
    _controller_values(put, ids, runs, ctrls, config)
    _ratio_values(put, ids, runs, ctrls, ref, rec)
    _estimate_values(put, ids, runs, rec)
    _prior_values(put, results, ids, runs, priors, rec)
    return out


def _controller_values(put, ids, runs, ctrls, config):
    deadtimes = sorted({cid[0] for cid in ids})
    gaps = sorted({cid[3] for cid in ids})
    for ctrl in ctrls:
        t = tag(ctrl)
        for metric in CASE_METRICS:
            unit, scale, what = METRICS[metric]
            put(f'{t}_{metric}', [_scaled(runs[cid][0][ctrl][metric], scale) for cid in ids],
                unit, f'{what}, {ctrl}, per case')
        peaks = [runs[cid][0][ctrl]['peak_ratio'] for cid in ids]
        put(f'{t}_peak_ratio_max', max(peaks), '', f'largest peak / f_d of {ctrl}')
        put(f'{t}_contact_losses_total', sum(runs[cid][0][ctrl]['contact_losses'] for cid in ids),
            '', f'contact losses of {ctrl}, all cases')
        for td in deadtimes:
            put(f'{t}_steady_rms_td_{tag(td)}',
                [runs[cid][0][ctrl]['steady_rms'] for cid in ids if cid[0] == td], 'N',
                f'steady RMS error of {ctrl}, the cases at T_d = {td:g} s')
        for gap in gaps:
            put(f'{t}_first_contact_{gap_tag(gap)}',
                [runs[cid][0][ctrl]['first_contact'] for cid in ids if cid[3] == gap], 's',
                f'first contact of {ctrl} after the step, the cases with a {1e3 * gap:g} mm gap')
    # The reference's peak on the first block, target and gap at each deadtime (the spike grows
    # with the deadtime).
    ref = config['reference']
    for cid in ids:
        if cid[1:] == ids[0][1:]:
            case = f'td_{tag(cid[0])}_{cid[1]}_{tag(cid[2])}n_{gap_tag(cid[3])}'
            put(f'{tag(ref)}_peak_ratio_{case}', runs[cid][0][ref]['peak_ratio'], '',
                f'peak / f_d of {ref}, {case_name(cid)}')


def _median(values):
    return _finite(statistics.median(values))


def _ratio_values(put, ids, runs, ctrls, ref, rec):
    r, f = tag(rec), tag(ref)
    nominal_rec = {cid: runs[cid][0][rec] for cid in ids}
    nominal_ref = {cid: runs[cid][0][ref] for cid in ids}
    ratio = {cid: nominal_rec[cid]['t_09'] / nominal_ref[cid]['t_09'] for cid in ids}
    floor = {cid: nominal_rec[cid]['floor_t09'] / nominal_ref[cid]['t_09'] for cid in ids}
    ranked = {cid: _inf(x) for cid, x in ratio.items()}
    worst = max(ranked, key=lambda cid: ranked[cid])
    put('floor_t_09', [nominal_rec[cid]['floor_t09'] for cid in ids], 's',
        'shortest time to 0.9 f_d with a peak of at most peak_limit f_d (the floor)')
    put(f't_09_{r}_over_{f}', [ratio[cid] for cid in ids], '',
        f'time to 0.9 f_d of {rec} / that of {ref}, per case')
    put(f't_09_{r}_over_{f}_median', _median(list(ranked.values())), '', 'its median')
    put(f't_09_{r}_over_{f}_max', _finite(ranked[worst]), '', 'its largest (null: never)')
    put(f't_09_{r}_over_{f}_worst_case', case_name(worst), '', 'the case of the largest')
    put('t_09_within_limit_cases', sum(1 for x in ranked.values() if x <= T09_RATIO_LIMIT), '',
        'cases whose time ratio meets the goal')
    put(f'floor_t_09_over_{f}', [floor[cid] for cid in ids], '',
        f'the floor / the time to 0.9 f_d of {ref}, per case')
    put('floor_exceeds_limit_cases', sum(1 for x in floor.values() if x > T09_RATIO_LIMIT), '',
        'cases where no controller with the peak goal can meet the time goal')
    put('floor_allows_limit_cases', sum(1 for x in floor.values() if x <= T09_RATIO_LIMIT), '',
        'cases where the floor allows the time goal')
    put(f't_09_{r}_over_floor', [nominal_rec[cid]['t_09'] / nominal_rec[cid]['floor_t09']
                                 for cid in ids], '', f'time to 0.9 f_d of {rec} / the floor')
    peaks = {cid: nominal_rec[cid]['peak_ratio'] for cid in ids}
    put(f'{r}_peak_ratio_worst_case', case_name(max(peaks, key=lambda cid: peaks[cid])), '',
        f'the case of the largest peak of {rec}')
    put('peak_over_limit_cases', sum(1 for x in peaks.values() if not x <= PEAK_LIMIT), '',
        f'cases where the peak of {rec} misses the goal')
    for ctrl in ctrls:
        if ctrl in (ref, rec):
            continue
        t = tag(ctrl)
        times = [_inf(runs[cid][0][ctrl]['t_09'] / nominal_rec[cid]['t_09']) for cid in ids]
        put(f't_09_{t}_over_{r}', [_finite(x) for x in times], '',
            f'time to 0.9 f_d of {ctrl} / that of {rec}, per case')
        put(f't_09_{t}_over_{r}_median', _median(times), '', 'its median')
        below = sum(1 for cid in ids
                    if runs[cid][0][ctrl]['steady_rms'] < nominal_rec[cid]['steady_rms'])
        put(f'{t}_steady_rms_below_{r}_cases', below, '',
            f'cases where the steady error of {ctrl} is below that of {rec}')


def _estimate_values(put, ids, runs, rec):
    r = tag(rec)
    m = [runs[cid][0][rec] for cid in ids]
    put(f'{r}_k_end', [x['k_end'] for x in m], 'N/m', f'K^_r at the end, {rec}, true priors')
    put(f'{r}_k_error', [100.0 * x['k_error'] for x in m], '%', 'its error')
    put(f'{r}_td_end', [x['td_end'] for x in m], 's', f'T^_d at the end, {rec}, true priors')
    put(f'{r}_td_error', [100.0 * x['td_error'] for x in m], '%', 'its error against T_tot')
    put(f'{r}_k_error_abs_max', max(100.0 * abs(x['k_error']) for x in m), '%',
        'largest |error| of K^_r at the end')
    put(f'{r}_td_error_min', min(100.0 * x['td_error'] for x in m), '%',
        'smallest error of T^_d at the end')
    put(f'{r}_td_error_max', max(100.0 * x['td_error'] for x in m), '%',
        'largest error of T^_d at the end')


def _prior_values(put, results, ids, runs, priors, rec):
    gaps = sorted({cid[3] for cid in ids})
    for prior in priors:
        p = f'prior_{prior_tag(prior)}'
        name = prior_name(prior)
        cids = [cid for cid in ids if prior in runs[cid][1]]
        m = [runs[cid][1][prior] for cid in cids]
        for metric in PRIOR_METRICS:
            unit, scale, what = METRICS[metric]
            put(f'{p}_{metric}', [_scaled(x[metric], scale) for x in m], unit,
                f'{what}, from {name}, per case')
        put(f'{p}_steady_ratio', [x['steady_rms'] / runs[cid][0][rec]['steady_rms']
                                  for x, cid in zip(m, cids)], '',
            f'steady error from {name} / that with the true priors')
        put(f'{p}_peak_ratio_max', max(x['peak_ratio'] for x in m), '',
            f'largest peak / f_d from {name}')
        e, within = ESTIMATE_OF[prior[0]]
        times = [_inf(x[f'{e}_converged']) for x in m]
        put(f'{p}_{e}_converged_median', _median(times), 's', 'median convergence time')
        put(f'{p}_{e}_converged_max', _finite(max(times)), 's', 'slowest (null: never)')
        slow = [(cid, t) for cid, t in zip(cids, times) if t > within]
        put(f'{p}_{e}_slow_runs', len(slow), '', 'runs slower than the goal')
        put(f'{p}_{e}_slow', [_finite(t) for _, t in slow] or None, 's',
            'their convergence times (null: none)')
        for gap in gaps:
            at = [_finite(t) for cid, t in slow if cid[3] == gap]
            put(f'{p}_{e}_slow_runs_{gap_tag(gap)}', len(at), '',
                f'runs slower than the goal, {1e3 * gap:g} mm gap')
            put(f'{p}_{e}_slow_{gap_tag(gap)}', at or None, 's',
                f'their convergence times, {1e3 * gap:g} mm gap (null: none)')
    prior_runs = [(c, r.metrics) for c, r in results.values() if c.prior is not None]
    for kind, (e, within) in ESTIMATE_OF.items():
        done = [(c, m) for c, m in prior_runs if c.prior[0] == kind]
        if not done:
            continue
        times = [_inf(m[f'{e}_converged']) for _, m in done]
        i = max(range(len(times)), key=lambda k: times[k])
        c, m = done[i]
        put(f'{e}_priors_runs', len(done), '', f'runs with a wrong prior on the {kind}')
        put(f'{e}_priors_within_runs', sum(1 for t in times if t <= within), '',
            'of them, converged in time')
        put(f'{e}_priors_slowest', _finite(times[i]), 's', 'the slowest (null: never)')
        put(f'{e}_priors_slowest_run', f'{case_name(c.case_id)}, {prior_name(c.prior)}', '',
            'its case and prior')
        put(f'{e}_priors_slowest_error', 100.0 * m[f'{e}_error'], '%', 'its final error')
    put('priors_contact_losses_total', sum(m['contact_losses'] for _, m in prior_runs), '',
        'contact losses of all runs with wrong priors')
    ratios = [(_inf(m['steady_rms'] / runs[c.case_id][0][rec]['steady_rms']), c, m)
              for c, m in prior_runs]
    if ratios:
        worst, c, m = max(ratios, key=lambda x: x[0])
        put('priors_steady_within_limit_runs',
            sum(1 for x, _, _ in ratios if x <= STEADY_RATIO_LIMIT), '',
            'runs with wrong priors whose steady error meets the goal')
        put('priors_steady_over_limit_runs',
            sum(1 for x, _, _ in ratios if not x <= STEADY_RATIO_LIMIT), '',
            'runs with wrong priors whose steady error misses the goal')
        put('priors_steady_ratio_max', _finite(worst), '', 'the largest steady error ratio')
        put('priors_steady_worst_run', f'{case_name(c.case_id)}, {prior_name(c.prior)}', '',
            'its case and prior')
        put('priors_steady_rms_worst', m['steady_rms'], 'N', 'its steady error')
        put('priors_steady_rms_worst_true', runs[c.case_id][0][rec]['steady_rms'], 'N',
            'the steady error of the same case with the true priors')


def plain(values):
    """Return summary ``values`` as ``{key: value}``, as the JSON holds them (``clean``)."""
    return {key: clean(x.value) for key, x in values.items()}


# ---------------------------------------------------------------- goals
def _fmt(value, fmt='{:.2f}', nan='-'):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return nan
    return fmt.format(value)


def goals(v):
    """
    Return the goals as ``[(name, met, figures)]`` from summary values ``v`` (``{key: value}``).

    ``figures`` is one line of the measured values. A goal without runs to judge it (a reduced
    study without wrong priors) is left out; one judged on no case is not met.
    """
    ref, rec = v['reference'], v['recommended']
    r, f = tag(rec), tag(ref)
    out = []
    over = v['peak_over_limit_cases']
    out.append((f"first-impact peak <= {v['peak_limit']:g} f_d in every case", over == 0,
                f"worst {v[f'{r}_peak_ratio_max']:.2f} f_d ({v[f'{r}_peak_ratio_worst_case']}); "
                f"{over} of {v['cases']} cases above"))
    losses = v[f'{r}_contact_losses_total']
    out.append(('no contact loss', losses == 0,
                f"{losses} contact losses in {v['cases']} cases"))
    ok = v['t_09_within_limit_cases']
    out.append((f"time to 0.9 f_d <= {v['t_09_ratio_limit']:g}x that of {ref}",
                ok == v['cases'],
                f"{ok} of {v['cases']} cases; worst {_fmt(v[f't_09_{r}_over_{f}_max'])}x "
                f"({v[f't_09_{r}_over_{f}_worst_case']}); the physical floor allows it in "
                f"{v['floor_allows_limit_cases']} of {v['cases']}"))
    tol = v['estimate_tolerance']
    for e, title in (('k', f"K^_r within {tol:g} % within {v['stiffness_within']:g} s of "
                           'contact'),
                     ('td', f"T^_d within {tol:g} % within {v['deadtime_within']:g} s of the "
                            'first motion')):
        if f'{e}_priors_runs' not in v:
            continue
        ok, n = v[f'{e}_priors_within_runs'], v[f'{e}_priors_runs']
        out.append((f'{title} from priors off', ok == n,
                    f"{ok} of {n} runs; slowest {_fmt(v[f'{e}_priors_slowest'])} s "
                    f"({v[f'{e}_priors_slowest_run']}; final error "
                    f"{v[f'{e}_priors_slowest_error']:+.1f} %)"))
    if v['prior_runs']:
        losses = v['priors_contact_losses_total']
        out.append(('wrong priors + estimation: no contact loss', losses == 0,
                    f"{losses} contact losses in {v['prior_runs']} runs"))
        ok = v['priors_steady_within_limit_runs']
        out.append((f"wrong priors + estimation: steady error <= {v['steady_ratio_limit']:g}x "
                    'that with the true values', ok == v['prior_runs'],
                    f"{ok} of {v['prior_runs']} runs; worst {_fmt(v['priors_steady_ratio_max'])}x "
                    f"({v['priors_steady_worst_run']})"))
    return out


def goal_lines(v):
    """Return the markdown lines of the goals (met / missed, with the figures)."""
    return [f"- {'met' if met else '**missed**'}: {name}: {figures}."
            for name, met, figures in goals(v)]
