"""
Force-control algorithms selectable by name in a scenario (the paper's and the baselines).

Every algorithm is built by ``make_controller(name, params, model, options)`` and offers what
``simulation.simulate`` needs: ``step(f, f_d, v) -> u`` once per period, ``reset()`` at
activation, and ``state`` (a ``controller.ControllerState``; fields an algorithm does not have
are 0). ``params`` is the scenario's ``ControllerParams`` (period, proxy and stabilizer values),
``model`` its ``QuasiStaticModel``, ``options`` the algorithm's own tuning values (a dict).
"""

from hydro_force_control.controller import ForceController


def _paper(params, model, options):
    if options:
        raise ValueError(f"algorithm 'paper' takes no options, got {sorted(options)}")
    return ForceController(params, model)


# name -> factory(params, model, options); 'paper' is eq. (13) or (36) by stabilizer_enabled.
ALGORITHMS = {'paper': _paper}


def make_controller(name, params, model, options=None):
    """Return a controller for algorithm ``name``; ``ValueError`` names unknown algorithms."""
    try:
        factory = ALGORITHMS[name]
    except KeyError:
        raise ValueError(f'unknown algorithm {name!r}; choose from {sorted(ALGORITHMS)}') from None
    return factory(params, model, dict(options or {}))
