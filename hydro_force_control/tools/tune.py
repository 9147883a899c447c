"""
Tabulate the linear margins of the proxy force controller and recommend a proxy viscosity.

For each proxy viscosity ``B_x`` it prints condition (24), the continuous-time delay margin and
phase margin of ``exp(-T_d s) G(s)`` (eq. 25) at the low gain crossover, and the largest stable
command delay of the sampled loop (ZOH plant, proxy 13a); then the smallest ``B_x`` giving the
requested phase margin at the given deadtime. ``--plot`` writes a Bode and Nyquist figure.
Defaults are the paper's rig (Sec. 5.1) with ``W_0`` and ``B`` of ``analysis.PAPER_RIG``.

Usage: ``tune --deadtime 0.3 --phase-margin 45 --plot tune.png``
(or ``python -m hydro_force_control.tools.tune``).
"""

import argparse
import math
import sys

from hydro_force_control import analysis
from hydro_force_control.plotting import pyplot


class _Parser(argparse.ArgumentParser):
    """ArgumentParser that reports errors as one line and exit code 2 (no usage dump)."""

    def error(self, message):
        self.exit(2, f'{self.prog}: error: {message}\n')


def _parser():
    rig = analysis.PAPER_RIG
    p = _Parser(prog='tune', description=__doc__.splitlines()[0])
    p.add_argument('--deadtime', type=float, default=0.03,
                   help='deadtime T_d from command to motion, s (default: 0.03, the rig)')
    p.add_argument('--phase-margin', type=float, default=45.0,
                   help='phase margin wanted at the deadtime, deg (default: 45)')
    p.add_argument('--stiffness', type=float, default=rig['K_r'],
                   help='environment stiffness K_r, N/m (default: 5e5, rubber block)')
    p.add_argument('--mass', type=float, default=rig['M'],
                   help='moving mass M, kg (default: 6)')
    p.add_argument('--viscosity', type=float, default=rig['B'],
                   help='plant (plus environment) viscosity B, N s/m (default: 550)')
    p.add_argument('--hydraulic-stiffness', type=float, default=rig['W_0'],
                   help='hydraulic stiffness W_0 at the contact position, N/m (default: 6.64e6)')
    p.add_argument('--proxy-mass', type=float, default=rig['M_x'],
                   help='proxy mass M_x, kg (default: 8)')
    p.add_argument('--proxy-viscosity', type=float, nargs='+',
                   default=[1.0e4, 5.0e4, 1.0e5, 2.0e5],
                   help='proxy viscosities B_x to tabulate, N s/m (default: 1e4 5e4 1e5 2e5)')
    p.add_argument('--period', type=float, default=0.01,
                   help='controller sampling period T, s (default: 0.01)')
    p.add_argument('--plot', metavar='PNG', help='write a Bode + Nyquist figure to this file')
    return p


def _table(plant, b_xs, deadtime, period):
    header = (f'{"B_x [N s/m]":>12} {"cond (24)":>10} {"DM low [s]":>10} '
              f'{"PM@Td [deg]":>11} {"w_c [rad/s]":>11} {"d_max [T]":>9} {"d_max [s]":>9} '
              f'{"DM all [s]":>10}')
    lines = [header, '-' * len(header)]
    for b_x in b_xs:
        loop = dict(plant, B_x=b_x)
        cond = analysis.stability_condition(**loop)
        m = analysis.margins(deadtime=deadtime, **loop)
        d = analysis.max_stable_delay_samples(T=period, **loop)
        # d = -1: the sampled loop is unstable even without delay (crossover near pi / T).
        samples, seconds = (f'{d:9d}', f'{d * period:9.3f}') if d >= 0 else ('unstable', '-')
        # A negative phase margin at T_d means eq. (13) is unstable at that deadtime: say so
        # (an angle such as -690 deg reads as a number to trust).
        pm = f'{m.phase_margin_deg:11.2f}' if m.phase_margin_deg >= 0.0 else f'{"unstable":>11}'
        lines.append(f'{b_x:12.4g} {cond:10.3e} {m.delay_margin:10.4f} {pm} '
                     f'{m.crossover_frequency:11.3f} {samples:>9} {seconds:>9} '
                     f'{m.min_delay_margin:10.4f}')
    return lines


def _plot(path, plant, b_xs, deadtime, period, recommended):
    import numpy as np
    plt = pyplot()

    omega = np.geomspace(1e-1, 1e4, 4000)
    # The Nyquist curve stops at the sampled controller's Nyquist frequency pi / T: beyond it
    # the delay only winds the curve around the origin (the resonance crossovers, Sec. 6 trap).
    nyquist = omega[omega <= math.pi / period]
    fig, (ax_mag, ax_ph, ax_ny) = plt.subplots(3, 1, figsize=(7.0, 11.0))
    cases = [(b_x, f'B_x = {b_x:.3g}') for b_x in b_xs]
    if recommended is not None:
        cases.append((recommended, f'B_x = {recommended:.3g} (recommended)'))
    for b_x, label in cases:
        g = analysis.loop_transfer(**dict(plant, B_x=b_x))
        response = g(1j * omega)
        ax_mag.loglog(omega, np.abs(response), label=label)
        ax_ph.semilogx(omega, np.degrees(np.unwrap(np.angle(response))), label=label)
        delayed = g(1j * nyquist, deadtime)
        ax_ny.plot(delayed.real, delayed.imag, label=label)
    ax_mag.axhline(1.0, color='k', lw=0.5)
    ax_mag.set_ylabel('|G| (-)')
    ax_mag.set_title('G(s), eq. (25)')
    ax_mag.legend(fontsize='small')
    # Phase of G without the delay; the delay's lag is drawn as the moving -180 deg line: the
    # phase margin at T_d is the gap between the two at the low crossover.
    ax_ph.semilogx(omega, -180.0 + np.degrees(deadtime * omega), 'k--', lw=0.8,
                   label=f'-180 deg + T_d omega (T_d = {deadtime:g} s)')
    ax_ph.axhline(-180.0, color='k', lw=0.5)
    ax_ph.set_ylim(-270.0, 90.0)
    ax_ph.set_ylabel('arg G (deg)')
    ax_ph.set_xlabel('omega (rad/s)')
    ax_ph.legend(fontsize='small')
    circle = np.linspace(0.0, 2.0 * math.pi, 361)
    ax_ny.plot(np.cos(circle), np.sin(circle), 'k', lw=0.5)
    ax_ny.plot([-1.0], [0.0], 'r+', ms=12)
    ax_ny.set_xlim(-3.0, 1.5)
    ax_ny.set_ylim(-3.0, 1.5)
    ax_ny.set_aspect('equal')
    ax_ny.set_xlabel('Re')
    ax_ny.set_ylabel('Im')
    ax_ny.set_title(f'Nyquist of exp(-T_d s) G(s), T_d = {deadtime:g} s, omega <= pi/T')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# Names of the analysis' keyword arguments as the user typed them, for error messages.
_OPTION_OF = {'K_r': '--stiffness', 'M': '--mass', 'B': '--viscosity',
              'W_0': '--hydraulic-stiffness', 'M_x': '--proxy-mass', 'B_x': '--proxy-viscosity',
              'T': '--period', 'deadtime': '--deadtime', 'phase_margin_deg': '--phase-margin'}


def _check_options(args):
    # The analysis accepts K_r = 0 (free space, Theorem 1); tuning needs a contact (K_r > 0).
    for option, value in (('--stiffness', args.stiffness), ('--period', args.period)):
        if not value > 0.0:
            raise ValueError(f'{option} must be positive, got {value!r}')


def main(argv=None):
    """Run the command; return the exit code (0, or 2 on bad input)."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a bad option (2, message printed)
        return exc.code
    plant = {'M': args.mass, 'B': args.viscosity, 'M_x': args.proxy_mass,
             'K_r': args.stiffness, 'W_0': args.hydraulic_stiffness}
    try:
        _check_options(args)
        lines = _table(plant, args.proxy_viscosity, args.deadtime, args.period)
        rec = analysis.recommend(args.deadtime, args.phase_margin, **plant)
    except ValueError as exc:
        name, _, rest = str(exc).partition(' ')
        print(f'tune: error: {_OPTION_OF.get(name, name)} {rest}', file=sys.stderr)
        return 2
    print(f'M = {args.mass:g} kg, B = {args.viscosity:g} N s/m, M_x = {args.proxy_mass:g} kg, '
          f'K_r = {args.stiffness:g} N/m, W_0 = {args.hydraulic_stiffness:g} N/m, '
          f'T = {args.period:g} s, T_d = {args.deadtime:g} s')
    print('\n'.join(lines))
    print('DM low: delay margin at the low gain crossover w_c; PM@Td: phase margin there with '
          'T_d; d_max: largest stable delay of the sampled loop; DM all: smallest delay margin '
          'over all crossovers of the continuous ideal-valve model (resonance trap).')
    print(f'recommended proxy_viscosity for {args.phase_margin:g} deg at T_d = '
          f'{args.deadtime:g} s: B_x = {rec.B_x:.4g} N s/m (w_c = {rec.crossover_frequency:.3g} '
          f'rad/s, closed-loop bandwidth {rec.bandwidth:.3g} rad/s = '
          f'{rec.bandwidth / (2.0 * math.pi):.3g} Hz)')
    print('These margins and the recommendation are for eq. (13), the proxy without the '
          'stabilizer (stabilizer_enabled: false). With the stabilizer on (eq. 36, the shipped '
          'config) the energy bound, not the phase margin, keeps the loop stable: the shipped '
          'B_x = 1e4 N s/m with T^_d = T_d is stable in the experiments (E3) although eq. (13) '
          'with it is unstable beyond d_max.')
    if args.plot:
        try:
            _plot(args.plot, plant, args.proxy_viscosity, args.deadtime, args.period, rec.B_x)
        except OSError as exc:
            print(f'tune: error: cannot write {args.plot}: {exc}', file=sys.stderr)
            return 2
        print(f'wrote {args.plot}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
