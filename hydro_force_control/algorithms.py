"""
Force-control algorithms by name: the interface they share and the one registry.

Every algorithm (the paper's and the baselines) satisfies :class:`Algorithm` and is built by
``make_controller(name, params, model, options)``: ``params`` is the ``ControllerParams``
(period, proxy and stabilizer values), ``model`` the ``QuasiStaticModel``, ``options`` the
algorithm's own tuning values (a mapping, validated against :attr:`AlgorithmEntry.options`).
The control loop (``control_loop.ControlLoop``), and through it the controller node,
``simulate()``, bag replay and ``compare``, only ever see this interface, so a new algorithm is
one class plus one :data:`ALGORITHMS` entry.

Names: ``'paper'`` (eq. 13 or 36 by ``stabilizer_enabled``), and the baselines of
``hydro_force_control.baselines``: ``'proxy_large_bx'``, ``'smith'``, ``'admittance'``, ``'pi'``
(each class documents its equations, tuning rule and options); and ``'identify'``, the
identification run of :mod:`hydro_force_control.excitation` (kind ``'excitation'``: it sets its
own commands and force levels, so comparisons of force controllers leave it out).
"""

from typing import Dict, NamedTuple, Protocol, runtime_checkable, Tuple

from hydro_force_control.baselines import (AdmittanceController, PIForceController, ProxyLargeBx,
                                           SmithPredictorProxy)
from hydro_force_control.controller import ControllerState, ForceController
from hydro_force_control.excitation import IdentificationExcitation, OPTIONS as EXCITATION


@runtime_checkable
class Algorithm(Protocol):
    """
    What the control loop needs of a force-control algorithm (SI units).

    ``step(f, f_d, v)`` (or ``step(f, f_d, v, position)`` when ``uses_position``) runs one
    period and returns the valve command ``u`` in [-1, 1]; non-finite inputs raise
    ``ValueError`` and change nothing. ``reset()`` restarts from rest (at activation).
    ``state`` is the last cycle's ``ControllerState``. ``set_params(params)`` is optional:
    with it, parameter changes keep the proxy; without it the loop rebuilds the algorithm.
    """

    uses_position: bool

    def step(self, f: float, f_d: float, v: float) -> float:
        """Run one cycle: measured force ``f`` (N), target ``f_d`` (N), velocity ``v`` (m/s)."""

    def reset(self) -> None:
        """Restart from a standing proxy (bumpless activation)."""

    @property
    def state(self) -> ControllerState:
        """Return what the last cycle computed."""


class AlgorithmEntry(NamedTuple):
    """
    One registered algorithm: its class, its options and its kind.

    ``options`` maps an option name to ``(unit, description)``; an option not given takes the
    class's default (most are computed by the algorithm's tuning rule). ``kind`` is
    ``'force control'`` (tracks the target force) or ``'excitation'`` (a test signal of its own).
    """

    cls: type
    options: Dict[str, Tuple[str, str]]
    summary: str
    kind: str = 'force control'


# Options several baselines share: their tuning rule's inputs, or B_x set by hand.
_TUNING = {
    'proxy_viscosity': ('N s/m', 'Proxy viscosity B_x (skips the tuning rule)'),
    'phase_margin_deg': ('deg', 'Phase margin the tuning rule aims at'),
    'rig_deadtime': ('s', "The rig's own deadtime from command to motion, added to T^_d by the "
                     'tuning rule'),
}
_W0 = {'hydraulic_stiffness': ('N/m', 'Hydraulic stiffness W_0 of the tuning model')}

#: name -> entry. The order is the order of reports and parameter tables.
ALGORITHMS = {
    'paper': AlgorithmEntry(ForceController, {}, 'eq. (13), or eq. (36) with the stabilizer'),
    'proxy_large_bx': AlgorithmEntry(
        ProxyLargeBx, {**_TUNING, **_W0},
        'eq. (13) with B_x from the phase margin at T^_d + rig deadtime'),
    'smith': AlgorithmEntry(SmithPredictorProxy, {
        'prediction_stiffness': ('N/m', 'Stiffness K_s of the force prediction (default K^_r)'),
        'window': ('s', 'Prediction window (default T^_d)'), **_TUNING, **_W0},
        'eq. (13) on the force predicted one deadtime ahead'),
    'admittance': AlgorithmEntry(AdmittanceController, {
        'position_gain': ('1/s', 'Gain of the inner position loop'),
        'crossover_fraction': ('1', 'Position-loop crossover as a fraction of 1/T_total'),
        **_TUNING}, 'proxy integrated to a position tracked by an inner position loop'),
    'pi': AlgorithmEntry(PIForceController, {
        'proportional_gain': ('1/N', 'Proportional gain on the force error'),
        'integral_gain': ('1/(N s)', 'Integral gain on the force error'),
        'operating_force': ('N', 'Force at which the valve gain is linearised'),
        'closed_loop_time_constant': ('s', 'SIMC closed-loop time constant'),
        'rig_deadtime': _TUNING['rig_deadtime']},
        'PI on the force error straight to the valve, SIMC tuning'),
    'identify': AlgorithmEntry(
        IdentificationExcitation, dict(EXCITATION),
        'identification run: open-loop pulses, guarded approach, force steps (identify fits '
        'the model to its recording)', kind='excitation'),
}


def make_controller(name, params, model, options=None):
    """Return the algorithm ``name``; ``ValueError`` names unknown algorithms and options."""
    try:
        entry = ALGORITHMS[name]
    except KeyError:
        raise ValueError(f'unknown algorithm {name!r}; choose from {sorted(ALGORITHMS)}') from None
    options = dict(options or {})
    unknown = sorted(set(options) - set(entry.options))
    if unknown:
        if not entry.options:
            raise ValueError(f'algorithm {name!r} takes no options, got {unknown}')
        raise ValueError(f'algorithm {name!r}: unknown options {unknown}; '
                         f'accepted: {sorted(entry.options)}')
    try:
        return entry.cls(params, model, **options)
    except ValueError as exc:
        if not entry.options:
            raise
        raise ValueError(f'algorithm {name!r}: {exc}') from None


def option_names(name):
    """Return the option names of algorithm ``name``."""
    return tuple(ALGORITHMS[name].options)
