"""
The simulated plant's parameters, presets, environments and output records.

:class:`PlantParams` with :data:`PRESETS` and :data:`ENVIRONMENTS`, and the plant's outputs
(:class:`Measurement`, :class:`Truth`).

Apart from the integrator (``sim.plant``) because a parameter set is data the node, the
scenarios, the docs tables and the calibration all read without the plant's numerics. The
model they parameterize is described in ``sim.plant`` and ``docs/plant.md``.
"""

from dataclasses import dataclass, field, replace
from typing import NamedTuple

from hydro_force_control.hydraulics import ActuatorParams
from hydro_force_control.spec import check_field_ranges, param
from hydro_force_control.text import one_of

P_ATM = 101325.0
"""Atmospheric pressure (Pa), used only by the entrained-air model (absolute pressure)."""

# Plant presets: name -> the fields that differ from the PlantParams defaults. Adding a preset is
# one entry here: PlantParams.preset, the plant node's `preset` parameter, the launch argument,
# the experiments' --preset and every error message and description take the names from it.
PRESETS = {
    # The defaults, calibrated to E0-E5 (reasons in the PlantParams docstring).
    'paper_lab': {},
    # Stress case: flow gain 1, no entrained air, no Coulomb/Stribeck friction, no sensor noise,
    # no load-check cracking pressure, and a hose modulus of 4.8 GPa so that
    # 1/(1/1.6 + 1/4.8) = 1.2 GPa, the bulk modulus behind the analysis' W_0 = 6.6e6 N/m
    # (docs/paper-notes.md, finding 2). Spool lag and transport delay (the rig's own deadtime)
    # are kept.
    'ideal': {'flow_gain': 1.0, 'air_fraction': 0.0, 'coulomb_friction': 0.0,
              'stribeck_friction': 0.0, 'pressure_noise_std': 0.0,
              'load_check_cracking_pressure': 0.0, 'hose_bulk_modulus': 4.8e9},
}

# Environments: kind -> contact stiffness / damping [paper Sec. 5.1 and docs/plant.md].
# 'free' has no contact at all (its values are unused); any other kind is a unilateral
# spring-damper at contact_position. Adding one is one entry here, as for PRESETS.
ENVIRONMENTS = {
    'free': {'environment_stiffness': 5.0e5, 'environment_damping': 500.0},
    'rubber': {'environment_stiffness': 5.0e5, 'environment_damping': 500.0},
    'steel': {'environment_stiffness': 1.0e6, 'environment_damping': 500.0},
}


@dataclass(frozen=True)
class PlantParams:
    """
    Parameters of the simulated plant, SI units (the defaults are the ``paper_lab`` preset).

    The circuit's Table 1 values come from ``actuator`` (one source of truth); every other field is
    plant-only, declared with ``spec.param`` like the controller's and the actuator's (the
    metadata validates on construction and drives the node parameters and the README tables).
    Assumed values and their reasons:

    * ``mass`` 6 kg: rod plus weight [paper Sec. 5.1].
    * ``viscosity`` 200 N s/m: the viscous part of the friction (docs/plant.md, section 4)
      [assumption].
    * ``stroke`` 0.20 m, ``contact_position`` 0.10 m, ``initial_position`` 0.0998 m: 0.2 mm short
      of the block, so the controller has a first impact to make, as in the paper's runs where the
      rod rests against the steel plate on the rubber [calibration]. (2 mm, the first guess, made
      the approach take seconds at the low flow gain below.)
    * ``head_dead_volume``, ``rod_dead_volume``, ``pump_line_volume`` 1e-4 m^3 [assumption,
      docs/plant.md section 4].
    * ``oil_bulk_modulus`` 1.6 GPa, ``hose_bulk_modulus`` 0.7 GPa, ``air_fraction`` 0.5 %
      [assumption, docs/plant.md section 4]. With the isothermal air model this gives
      ``E ~ 0.34 GPa`` and a hydraulic stiffness ``W ~ 1.8e6 N/m`` at ~200 N of contact force,
      inside the 0.7e6-2e6 N/m the calibration aimed at (docs/plant.md, section 5).
    * ``transition_pressure`` (p_cr) 1e4 Pa [assumption, Simscape-like].
    * ``relief_override`` 0.1 MPa [assumption].
    * ``load_check_cracking_pressure`` 0.03 MPa [assumption, typical 0.02-0.05 MPa].
    * ``makeup_conductance`` 4e-6 m^3/(s Pa): the make-ups pass 10 Q at 1 kPa below tank; the
      remaining tiny undershoot is projected away, so they act as ideal checks.
    * spool 20 Hz, damping 0.7, no dead zone [assumption]; ``transport_delay`` 0.02 s so that the
      delay plus the spool lag and the pressure build-up give the rig's ~0.03 s from command to
      motion (E0: 30 ms in both directions) [paper Sec. 5.2, calibration].
    * ``flow_gain`` 0.3 with ``flow_gain_knee`` 1.0 [calibration]: a flow-gain deficit at small
      openings lowers the small-signal loop gain (docs/plant.md, section 5). A reduced loop
      model needed g ~ 0.35-0.5; this plant has more lag (spool, transport
      delay, air) and needs 0.3 for Experiment I to converge on steel as well as rubber. Higher
      g (0.5) gives E5(b) a higher gain (0.85 at 0.125 Hz instead of 0.55) but doubles the
      first-impact overshoot of E3 and makes E1 on steel ring (53 % overshoot).
    * friction: Coulomb 50 N [assumption] with its sign smoothed over
      2 mm/s [calibration]. Seals show pre-sliding (a stiff, damped regime) below a few mm/s;
      with a sharp sign (1e-4 m/s, the first guess) the rod sticks, the loop then sees the oil
      stiffness W instead of the series of W and K_r, and Experiment I limit-cycles at ~8 Hz,
      unlike the paper's rig. The Stribeck peak defaults to the Coulomb level (no hump): the
      textbook 80 N at 5 mm/s has a negative slope of ~5e3 N s/m, steeper than
      ``B + B_r``, which makes the contact mode (~700 rad/s) stick-slip; that limit cycle is only
      resolved with ``internal_step`` <= ~1e-4 s and is damped away by larger backward-Euler
      steps, so the result would depend on the step. Set ``stribeck_friction=80`` (and a small
      step) to study it.
    * environment: rubber ``K_r = 5e5 N/m`` [paper], ``B_r = 500 N s/m`` (within the 300-1000 N s/m
      that rubber loss factors give); steel ``1e6 N/m`` effective [from the paper's swing],
      500 N s/m [assumption]. No relaxing branch by default (``environment_relaxation_stiffness``
      0).
    * ``pressure_sensor_time_constant`` 0: the transducers' own response (~1 ms) is far faster
      than the 10 ms control period [assumption].
    * end stops 1e8 N/m, 5e4 N s/m (about critical damping of 6 kg) [assumption].
    * pressure noise 2 kPa std [assumption]; encoder 5 um [paper Sec. 5.1].
    * ``initial_head_pressure`` 0.3 MPa, with the rod pressure set for zero hydraulic force
      (a rod at rest after an earlier motion holds some pressure) [assumption].
    * ``internal_step`` 1e-3 s: backward Euler is stable at any step; 1e-3 s keeps the cost of
      ``advance(u, 0.01)`` low while the step-refinement error stays small (see the tests).
    """

    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    # Every range below is closed ([lo, hi]: lo_open=False); zero is a valid value of many.
    mass: float = param(6.0, 'moving mass M of eq. (10b)', 'kg', 1e-3, 1e4, lo_open=False)
    viscosity: float = param(200.0, 'viscosity B of eq. (10b)', 'N s/m', 0.0, 1e6,
                             lo_open=False)
    stroke: float = param(0.20, 'cylinder stroke (p in [0, stroke])', 'm', 1e-3, 10.0,
                          lo_open=False)
    contact_position: float = param(0.10, 'rod position where the environment starts', 'm',
                                    0.0, 10.0, lo_open=False)
    initial_position: float = param(0.0998, 'rod position at t = 0 and after reset()', 'm',
                                    0.0, 10.0, lo_open=False)
    head_dead_volume: float = param(1e-4, 'head chamber volume at p = 0 (V_h0)', 'm^3',
                                    1e-7, 1.0, lo_open=False)
    rod_dead_volume: float = param(1e-4, 'rod chamber volume at p = stroke (V_r0)', 'm^3',
                                   1e-7, 1.0, lo_open=False)
    pump_line_volume: float = param(1e-4, 'volume of the pump line (V_s)', 'm^3', 1e-7, 1.0,
                                    lo_open=False)
    oil_bulk_modulus: float = param(1.6e9, 'bulk modulus of air-free oil', 'Pa', 1e7, 1e11,
                                    lo_open=False)
    hose_bulk_modulus: float = param(0.7e9, 'effective modulus of hose and wall compliance',
                                     'Pa', 1e7, 1e12, lo_open=False)
    air_fraction: float = param(0.005, 'entrained air volume fraction at atmospheric pressure',
                                '1', 0.0, 0.2, lo_open=False)
    transition_pressure: float = param(1e4, 'orifice regularisation pressure p_cr', 'Pa',
                                       1.0, 1e6, lo_open=False)
    relief_override: float = param(1e5, 'pressure rise above set at which a relief passes Q',
                                   'Pa', 1.0, 1e7, lo_open=False)
    load_check_cracking_pressure: float = param(3e4, 'cracking pressure of the load check',
                                                'Pa', 0.0, 1e6, lo_open=False)
    makeup_conductance: float = param(4e-6, 'linear conductance of each make-up check below '
                                      'tank pressure', 'm^3/(s Pa)', 1e-12, 1.0, lo_open=False)
    spool_natural_frequency: float = param(20.0, 'natural frequency of the spool lag', 'Hz',
                                           0.1, 1e4, lo_open=False)
    spool_damping: float = param(0.7, 'damping ratio of the spool lag', '1', 0.0, 10.0,
                                 lo_open=False)
    spool_dead_zone: float = param(0.0, 'spool dead zone as a fraction of full opening', '1',
                                   0.0, 0.5, lo_open=False)
    flow_gain: float = param(0.3, 'flow-gain ratio g at small openings', '1', 1e-3, 1.0,
                             lo_open=False)
    flow_gain_knee: float = param(1.0, 'opening at which the flow gain reaches flow_gain_at_knee',
                                  '1',
                                  1e-3, 1.0, lo_open=False)
    flow_gain_at_knee: float = param(1.0, 'flow-gain ratio at the knee (then linear to 1 at full '
                                     'opening)', '1', 1e-3, 1.0, lo_open=False)
    transport_delay: float = param(0.02, 'transport delay of the command inside the plant',
                                   's', 0.0, 10.0, lo_open=False)
    coulomb_friction: float = param(50.0, 'Coulomb friction force', 'N', 0.0, 1e5,
                                    lo_open=False)
    stribeck_friction: float = param(50.0, 'friction peak at zero velocity (Stribeck)', 'N',
                                     0.0, 1e5, lo_open=False)
    stribeck_velocity: float = param(5e-3, 'Stribeck velocity', 'm/s', 1e-6, 10.0,
                                     lo_open=False)
    friction_smoothing_velocity: float = param(2e-3, 'velocity scale of the smoothed sign',
                                               'm/s', 1e-8, 1.0, lo_open=False)
    environment: str = param('rubber', f'environment kind: {one_of(ENVIRONMENTS, quote=True)}',
                             '', choices=ENVIRONMENTS)
    environment_stiffness: float = param(5e5, 'contact stiffness K_r', 'N/m', 0.0, 1e10,
                                         lo_open=False)
    environment_damping: float = param(500.0, 'contact damping B_r', 'N s/m', 0.0, 1e7,
                                       lo_open=False)
    environment_relaxation_stiffness: float = param(
        0.0, 'stiffness of the relaxing (Maxwell) branch of the contact', 'N/m', 0.0, 1e10,
        lo_open=False)
    environment_relaxation_time: float = param(
        0.2, 'relaxation time of that branch (its damping / its stiffness)', 's', 1e-3, 100.0,
        lo_open=False)
    end_stop_stiffness: float = param(1e8, 'stiffness of the end stops', 'N/m', 1e3, 1e11,
                                      lo_open=False)
    end_stop_damping: float = param(5e4, 'damping of the end stops', 'N s/m', 0.0, 1e8,
                                    lo_open=False)
    external_force: float = param(0.0, 'external force g of eq. (10b), positive extends', 'N',
                                  -1e6, 1e6, lo_open=False)
    pressure_noise_std: float = param(2e3, 'std of the pressure sensor noise', 'Pa', 0.0, 1e6,
                                      lo_open=False)
    noise_seed: int = param(0, 'seed of the sensor-noise generator', '', 0, 2 ** 63 - 1,
                            lo_open=False)
    pressure_sensor_time_constant: float = param(
        0.0, 'time constant of the pressure sensors (first-order lag; 0: none)', 's', 0.0, 0.1,
        lo_open=False)
    encoder_resolution: float = param(5e-6, 'encoder resolution', 'm', 1e-9, 1e-2,
                                      lo_open=False)
    initial_head_pressure: float = param(3e5, 'head pressure at t = 0 (rod pressure balances '
                                         'it to zero force)', 'Pa', 0.0, 1e8, lo_open=False)
    internal_step: float = param(1e-3, 'backward-Euler internal step', 's', 1e-6, 1e-2,
                                 lo_open=False)

    def __post_init__(self):
        if not isinstance(self.actuator, ActuatorParams):
            raise ValueError(f'actuator must be an ActuatorParams, got {self.actuator!r}')
        check_field_ranges(self)
        if self.contact_position > self.stroke:
            raise ValueError(f'contact_position must be <= stroke ({self.stroke}), '
                             f'got {self.contact_position!r}')
        if self.initial_position > self.stroke:
            raise ValueError(f'initial_position must be <= stroke ({self.stroke}), '
                             f'got {self.initial_position!r}')
        if self.stribeck_friction < self.coulomb_friction and self.stribeck_friction > 0.0:
            raise ValueError('stribeck_friction must be 0 or >= coulomb_friction, '
                             f'got {self.stribeck_friction!r}')
        a = self.actuator
        if self.initial_head_pressure > a.P_hM:
            raise ValueError(f'initial_head_pressure must be <= P_hM ({a.P_hM}), '
                             f'got {self.initial_head_pressure!r}')
        if self.initial_head_pressure * a.A_h / a.A_r > a.P_rM:
            raise ValueError('initial_head_pressure must be <= P_rM A_r / A_h '
                             f'({a.P_rM * a.A_r / a.A_h}), got {self.initial_head_pressure!r}')

    @staticmethod
    def preset_names():
        """Return the preset names accepted by ``preset`` (the keys of ``PRESETS``)."""
        return tuple(PRESETS)

    @staticmethod
    def environment_names():
        """Return the environment kinds accepted by ``preset`` and ``environment``."""
        return tuple(ENVIRONMENTS)

    @classmethod
    def preset(cls, name, environment='rubber', **overrides):
        """
        Return the preset ``name`` (a key of ``PRESETS``) on ``environment``.

        ``environment`` (a key of ``ENVIRONMENTS``) sets the contact stiffness and damping,
        then the preset's own values apply (its optional ``'environments'`` entry holds values
        for one environment only, e.g. the rubber's damping), then ``overrides`` replace any
        field.
        """
        if not isinstance(name, str) or name not in PRESETS:
            raise ValueError(f'name must be one of {tuple(PRESETS)}, got {name!r}')
        if not isinstance(environment, str) or environment not in ENVIRONMENTS:
            raise ValueError(
                f'environment must be one of {tuple(ENVIRONMENTS)}, got {environment!r}')
        preset = dict(PRESETS[name])
        per_environment = preset.pop('environments', {}).get(environment, {})
        values = {'environment': environment, **ENVIRONMENTS[environment], **preset,
                  **per_environment, **overrides}
        return cls(**values)

    def replace(self, **changes):
        """Return a copy with some fields changed (validated again)."""
        return replace(self, **changes)


class Measurement(NamedTuple):
    """Sensor values: time (s), gauge head / rod pressures (Pa), encoder position (m)."""

    t: float
    head_pressure: float
    rod_pressure: float
    position: float


class Truth(NamedTuple):
    """
    Ground truth for analysis (SI units, gauge pressures).

    ``contact_force`` is the (non-negative) force the environment pushes the rod back with;
    ``in_contact`` is geometric (``position > contact_position`` and an environment present), so
    it can be true with zero force while the block lets go faster than it recovers; ``spool`` is
    the spool position (opening ratio before dead zone and flow gain); ``at_relief`` is true when
    a port relief is open or the force is at a relief limit.
    """

    t: float
    hydraulic_force: float
    contact_force: float
    position: float
    velocity: float
    in_contact: bool
    spool: float
    pump_pressure: float
    head_pressure: float
    rod_pressure: float
    at_relief: bool


STATE_NAMES = ('pump_pressure', 'head_pressure', 'rod_pressure', 'position', 'velocity',
               'spool', 'spool_rate', 'relaxation_displacement')
