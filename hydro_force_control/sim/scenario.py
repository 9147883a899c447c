"""
Scenarios: one closed-loop run described as data (controller, plant, deadtime, target, timing).

A scenario file is YAML (``config/scenarios/*.yaml``); :meth:`Scenario.from_dict` refuses
unknown keys and invalid values with one-line ``ValueError`` messages. No ROS import.
"""

from dataclasses import dataclass, field, fields, replace
import math
from typing import Optional, Tuple

from hydro_force_control.algorithms import make_controller
from hydro_force_control.controller import ControllerParams
from hydro_force_control.deadtime import delay_samples
from hydro_force_control.hydraulics import ActuatorParams, QuasiStaticModel
from hydro_force_control.sim.plant import PlantParams
from hydro_force_control.target import TargetProfile
from hydro_force_control.yamlio import load_yaml


@dataclass(frozen=True)
class Scenario:
    """
    One closed-loop run: controller, plant, software deadtime, target and timing (SI units).

    ``actuator`` is the controller's model of the circuit (Theta_s and the force from the
    pressures); it defaults to Table 1 and may differ from ``plant.actuator`` on purpose.
    ``command``, if set, replaces the controller by an open-loop valve command profile
    ``u(t)`` (clipped to [-1, 1]), as in the paper's deadtime experiment (Sec. 5.2, E0).
    ``algorithm`` names the controller (``algorithms.ALGORITHMS``: 'paper' is eq. 13/36) and
    ``algorithm_options`` its own tuning values as (name, value) pairs.
    """

    controller: ControllerParams = field(default_factory=ControllerParams)
    plant: PlantParams = field(default_factory=lambda: PlantParams.preset('paper_lab'))
    deadtime: float = 0.0
    target: TargetProfile = field(
        default_factory=lambda: TargetProfile.steps([0.0, 200.0, 700.0, 200.0, 700.0],
                                                    [0.0, 2.0, 7.0, 12.0, 17.0]))
    start_time: float = 2.0
    duration: float = 22.0
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    name: str = 'scenario'
    command: Optional[TargetProfile] = None
    algorithm: str = 'paper'
    algorithm_options: Tuple[Tuple[str, float], ...] = ()

    def __post_init__(self):
        for name in ('deadtime', 'start_time', 'duration'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be a finite number >= 0 s, got {value!r}')
        if self.duration <= 0.0:
            raise ValueError(f'duration must be > 0 s, got {self.duration!r}')
        delay_samples(self.deadtime, self.controller.period)
        make_controller(self.algorithm, self.controller, QuasiStaticModel(self.actuator),
                        dict(self.algorithm_options))

    @property
    def steps(self):
        """Return the number of controller samples in the run."""
        return int(round(self.duration / self.controller.period))

    @classmethod
    def from_dict(cls, spec, base=None):
        """
        Build a scenario from a mapping (the YAML layout), on top of ``base`` (or defaults).

        Keys: ``name``, ``deadtime``, ``start_time``, ``duration``, ``controller`` (fields of
        ``ControllerParams``), ``plant`` (``preset``, ``environment`` and fields of
        ``PlantParams``, with ``actuator`` for its circuit), ``actuator`` (the controller's
        model), ``target`` (``steps`` or ``chirp``), ``command`` (an open-loop valve profile
        in the same form, instead of the controller) and ``algorithm`` (a name, or a mapping
        with ``name`` and the algorithm's options). Unknown keys are errors.
        """
        if not isinstance(spec, dict):
            raise ValueError(f'a scenario must be a mapping, got {type(spec).__name__}')
        base = base if base is not None else cls()
        known = {f.name for f in fields(cls)} - {'algorithm_options'}  # via 'algorithm'
        unknown = sorted(set(spec) - known)
        if unknown:
            raise ValueError(f'unknown scenario keys {unknown}; known: {sorted(known)}')
        changes = {}
        for key in ('name', 'deadtime', 'start_time', 'duration'):
            if key in spec:
                changes[key] = spec[key]
        if 'controller' in spec:
            changes['controller'] = _replace_fields(base.controller, spec['controller'],
                                                    'controller')
        if 'actuator' in spec:
            changes['actuator'] = _replace_fields(base.actuator, spec['actuator'], 'actuator')
        if 'plant' in spec:
            changes['plant'] = _plant_from_dict(base.plant, spec['plant'])
        if 'target' in spec:
            changes['target'] = TargetProfile.from_dict(spec['target'])
        if 'algorithm' in spec:
            algo = spec['algorithm']
            if isinstance(algo, str):
                algo = {'name': algo}
            if not isinstance(algo, dict) or 'name' not in algo:
                raise ValueError(
                    f'algorithm must be a name or a mapping with a name, got {algo!r}')
            algo = dict(algo)
            changes['algorithm'] = str(algo.pop('name'))
            changes['algorithm_options'] = tuple(sorted(algo.items()))
        if 'command' in spec:
            changes['command'] = (None if spec['command'] is None
                                  else TargetProfile.from_dict(spec['command']))
        try:
            return replace(base, **changes)
        except TypeError as exc:
            raise ValueError(f'scenario: {exc}') from None

    @classmethod
    def from_yaml(cls, path):
        """Load a scenario file (the ``scenario:`` block of an experiment file, or the file)."""
        spec = load_yaml(path)
        return cls.from_dict(spec.get('scenario', spec) if isinstance(spec, dict) else spec)


def _replace_fields(obj, changes, what):
    if not isinstance(changes, dict):
        raise ValueError(f'{what} must be a mapping, got {changes!r}')
    known = {f.name: f for f in fields(obj)}
    unknown = sorted(set(changes) - set(known))
    if unknown:
        raise ValueError(f'unknown {what} parameters {unknown}')
    clean = {}
    for key, value in changes.items():
        default = getattr(obj, key)
        # YAML writes 5 for 5.0; accept ints for float fields but never bools for numbers.
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        clean[key] = value
    try:
        return replace(obj, **clean)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{what}: {exc}') from None


def _plant_from_dict(base, spec):
    if not isinstance(spec, dict):
        raise ValueError(f'plant must be a mapping, got {spec!r}')
    spec = dict(spec)
    preset = spec.pop('preset', None)
    environment = spec.pop('environment', None)
    actuator = spec.pop('actuator', None)
    if preset is not None or environment is not None:
        try:
            plant = PlantParams.preset(preset or 'paper_lab',
                                       environment=environment or 'rubber')
        except (TypeError, ValueError, KeyError) as exc:
            raise ValueError(f'plant: {exc}') from None
    else:
        plant = base
    if actuator is not None:
        spec['actuator'] = _replace_fields(plant.actuator, actuator, 'plant actuator')
    return _replace_fields(plant, spec, 'plant')
