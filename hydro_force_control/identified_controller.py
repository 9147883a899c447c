"""
The controller an identification gives: its ``tune`` rule, ROS parameters and params file.

:func:`tuned_controller` is the ``tune`` rule for the identified values (also the reference
of the identification goals, given the true values); :func:`controller_values` and
:func:`params_file_text` turn an :class:`hydro_force_control.identification.Identification`
into the file the controller node and ``bag replay --params`` load (``identify`` writes it as
``controller.yaml``). No ROS.
"""

from dataclasses import replace
import math

from hydro_force_control import analysis

#: Phase margin of the B_x recommendation (deg; docs/tuning.md: 45-60).
PHASE_MARGIN_DEG = 45.0
#: Parameters the identified controller file leaves out: the run's wiring, and options of
#: the identification algorithm (they are not parameters of the paper's controller).
WIRING = ('algorithm', 'lockstep', 'target_scenario', 'use_sim_time',
          'start_type_description_service')


def tuned_controller(base, deadtime, stiffness, mass, hydraulic_stiffness=None):
    """
    Return ``(ControllerParams, recommendation)``: ``base`` tuned for the identified values.

    ``T^_d`` = ``deadtime``, ``K^_r`` = ``stiffness``, ``M^`` = ``mass``, the stabilizer on,
    and ``B_x`` the smallest proxy viscosity with ``PHASE_MARGIN_DEG`` at the deadtime plus
    half a control period (the zero-order hold of the sampled controller delays by ``T / 2``
    on average, which matters at short deadtimes): ``analysis.recommend``, what ``tune``
    prints, with ``W_0`` (default ``tune``'s) and the plant viscosity of ``tune``.
    """
    rig = analysis.PAPER_RIG
    w0 = rig['W_0'] if hydraulic_stiffness is None else hydraulic_stiffness
    rec = analysis.recommend(deadtime + 0.5 * base.period, PHASE_MARGIN_DEG,
                             M=max(mass, 1e-3), B=rig['B'], M_x=base.proxy_mass,
                             K_r=stiffness, W_0=w0)
    params = replace(base, estimated_deadtime=float(min(deadtime, 10.0)),
                     estimated_stiffness=float(stiffness), estimated_mass=float(max(mass, 0.0)),
                     proxy_viscosity=float(rec.B_x), stabilizer_enabled=True)
    return params, rec


def controller_values(ident, recorded=None):
    """
    Return the identified controller's ROS parameters (``{name: value}``).

    The recorded parameters of the run (``recorded``, ROS names) are kept except the run's
    wiring (:data:`WIRING`); the algorithm options the run had set (``identify.*``) become
    NaN, "not set", so that the file also applies over the run's recorded parameters
    (``bag replay --params``); the identified values replace theirs and ``algorithm`` is
    ``'paper'``, so the file runs the paper's controller (eq. 36).
    """
    from dataclasses import fields
    out = {}
    for name, value in (recorded or {}).items():
        if name in WIRING:
            continue
        if '.' in name and not name.startswith('actuator.'):
            out[name] = math.nan        # an algorithm option of the run: not set
            continue
        out[name] = value
    for f in fields(ident.controller):
        out[f.name] = getattr(ident.controller, f.name)
    for f in fields(ident.actuator):
        out[f'actuator.{f.name}'] = getattr(ident.actuator, f.name)
    out['algorithm'] = 'paper'
    return out


def params_file_text(values, node='controller'):
    """
    Return ``values`` as a ROS params file; NaN (an unset option) is written ``.nan``.

    Floats keep their exact value; ``rcl`` and the package's YAML readers read ``.nan`` as
    the NaN that means "not set" for an algorithm option.
    """
    import yaml
    return yaml.safe_dump({node: {'ros__parameters': dict(sorted(values.items()))}},
                          sort_keys=False)
