"""
Force-control algorithms selectable by name in a scenario (the paper's and the baselines).

Every algorithm is built by ``make_controller(name, params, model, options)`` and offers what
``simulation.simulate`` needs: ``step(f, f_d, v) -> u`` once per period, ``reset()`` at
activation, and ``state`` (a ``controller.ControllerState``; fields an algorithm does not have
are 0). ``params`` is the scenario's ``ControllerParams`` (period, proxy and stabilizer values),
``model`` its ``QuasiStaticModel``, ``options`` the algorithm's own tuning values (a dict).
An algorithm with ``uses_position = True`` gets the encoder position as a 4th ``step`` argument.

Names: ``'paper'`` (eq. 13 or 36 by ``stabilizer_enabled``), and the baselines of
``hydro_force_control.baselines``: ``'proxy_large_bx'``, ``'smith'``, ``'admittance'``, ``'pi'``
(each class documents its equations, tuning rule and options).
"""

from hydro_force_control.baselines import (AdmittanceController, PIForceController,
                                           ProxyLargeBx, SmithPredictorProxy)
from hydro_force_control.controller import ForceController


def _paper(params, model, options):
    if options:
        raise ValueError(f"algorithm 'paper' takes no options, got {sorted(options)}")
    return ForceController(params, model)


def _baseline(name, cls):
    def factory(params, model, options):
        unknown = sorted(set(options) - set(cls.OPTIONS))
        if unknown:
            raise ValueError(f'algorithm {name!r}: unknown options {unknown}; '
                             f'accepted: {sorted(cls.OPTIONS)}')
        try:
            return cls(params, model, **options)
        except ValueError as exc:
            raise ValueError(f'algorithm {name!r}: {exc}') from None
    factory.__doc__ = f'Build :class:`{cls.__name__}` (algorithm {name!r}).'
    return factory


# name -> factory(params, model, options); 'paper' is eq. (13) or (36) by stabilizer_enabled.
ALGORITHMS = {
    'paper': _paper,
    'proxy_large_bx': _baseline('proxy_large_bx', ProxyLargeBx),
    'smith': _baseline('smith', SmithPredictorProxy),
    'admittance': _baseline('admittance', AdmittanceController),
    'pi': _baseline('pi', PIForceController),
}


def make_controller(name, params, model, options=None):
    """Return a controller for algorithm ``name``; ``ValueError`` names unknown algorithms."""
    try:
        factory = ALGORITHMS[name]
    except KeyError:
        raise ValueError(f'unknown algorithm {name!r}; choose from {sorted(ALGORITHMS)}') from None
    return factory(params, model, dict(options or {}))
