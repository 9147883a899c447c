"""
The ``tune`` study: the stability analysis of eq. (25) on the paper's rig, as named results.

What ``tune`` prints by default for the paper's rig (``analysis.PAPER_RIG``: ``M``, ``B``,
``M_x``, ``K_r``, ``W_0``; ``T = 0.01 s``): condition (24), the closed-loop eigenvalues, the
continuous delay margin at the low gain crossover and the largest stable delay of the sampled
loop for ``B_x`` = 1e4, 5e4, 1e5, 2e5 N s/m, and the ``B_x`` recommendation for 45 deg of phase
margin at ``T_d`` = 0.03, 0.1, 0.3 and 0.6 s. Seconds; no simulation.
"""

import math

from hydro_force_control import analysis
from hydro_force_control.study.results import Value
from hydro_force_control.text import markdown_table

#: The proxy viscosities of tune's default table (N s/m) and the deadtimes of its
#: recommendations (s).
PROXY_VISCOSITIES = (1e4, 5e4, 1e5, 2e5)
DEADTIMES = (0.03, 0.1, 0.3, 0.6)
PHASE_MARGIN_DEG = 45.0
PERIOD = 0.01


def _tag(x):
    """Return a key fragment of a number: 1e4 -> '1e4', 0.03 -> '0p03'."""
    if x >= 1000:
        return f'{x:.0e}'.replace('e+0', 'e')
    return f'{x:g}'.replace('.', 'p')


def doc_run(jobs=1):
    """Return the analysis ``tune`` prints for the paper's rig (``jobs`` is unused: seconds)."""
    rig = analysis.PAPER_RIG
    plant = {k: rig[k] for k in ('M', 'B', 'M_x', 'K_r', 'W_0')}
    return {'plant': plant,
            'recommend': {td: analysis.recommend(td, PHASE_MARGIN_DEG, **plant)
                          for td in DEADTIMES},
            'table': {b_x: {'cond': analysis.stability_condition(B_x=b_x, **plant),
                            'eigenvalues': analysis.eigenvalues(B_x=b_x, **plant),
                            'delay_margin': analysis.delay_margin(B_x=b_x, **plant),
                            'd_max': analysis.max_stable_delay_samples(T=PERIOD, B_x=b_x,
                                                                       **plant)}
                      for b_x in PROXY_VISCOSITIES}}


def summary(result):
    """Return the named results of :func:`doc_run` (``{key: Value}``)."""
    out = {}
    for b_x, row in result['table'].items():
        t = _tag(b_x)
        out[f'condition_24_bx_{t}'] = Value(row['cond'], '', f'left side of (24), B_x = {t}')
        out[f'delay_margin_low_bx_{t}'] = Value(
            row['delay_margin'], 's', f'continuous delay margin at the low crossover, B_x = {t}')
        out[f'max_stable_delay_samples_bx_{t}'] = Value(
            row['d_max'], 'samples', f'largest stable delay of the sampled loop, B_x = {t}')
        eig = list(row['eigenvalues'])
        pair = next(z for z in eig if z.imag > 0)
        reals = sorted((z.real for z in eig if abs(z.imag) == 0), key=abs, reverse=True)
        out[f'eigen_pair_real_bx_{t}'] = Value(pair.real, '1/s', 'complex pair, real part')
        out[f'eigen_pair_imag_bx_{t}'] = Value(pair.imag, 'rad/s', 'complex pair, imaginary part')
        out[f'eigen_reals_bx_{t}'] = Value(reals, '1/s', 'real eigenvalues, largest first')
    out['proxy_viscosities'] = Value(list(PROXY_VISCOSITIES), 'N s/m', 'the B_x of the table')
    out['deadtimes'] = Value(list(DEADTIMES), 's', 'the deadtimes of the recommendations')
    for td, rec in result['recommend'].items():
        t = _tag(td)
        out[f'recommend_bx_td_{t}'] = Value(rec.B_x, 'N s/m',
                                            f'smallest B_x with 45 deg at T_d = {td} s')
        out[f'recommend_crossover_td_{t}'] = Value(rec.crossover_frequency, 'rad/s',
                                                   f'gain crossover at that B_x, T_d = {td} s')
        out[f'recommend_bandwidth_td_{t}'] = Value(rec.bandwidth / (2 * math.pi), 'Hz',
                                                   f'closed-loop bandwidth, T_d = {td} s')
    return out


def _two_digits(x):
    text = f'{x:.2g}'
    return text if '.' in text or 'e' in text else f'{x:.1f}'


def _recommend_table(values):
    from hydro_force_control.study.markers import sci
    rows = []
    for td in values['deadtimes']:
        t = _tag(td)
        rows.append((f'{td:g} s', f"{sci(values[f'recommend_bx_td_{t}'], 2)} N s/m",
                     f"{values[f'recommend_crossover_td_{t}']:.1f} rad/s",
                     f"{_two_digits(values[f'recommend_bandwidth_td_{t}'])} Hz"))
    return markdown_table(('`T_d`', 'recommended `B_x` for 45 deg (rubber, `W_0` = 6.64e6)',
                           'crossover `w_c`', 'closed-loop bandwidth'), rows)


#: The blocks of the docs rendered from this study's results (``tools.docs``).
DOC_BLOCKS = {'tune-recommend-table': ('tune', _recommend_table)}
