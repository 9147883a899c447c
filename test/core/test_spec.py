"""The declaration helpers of ``spec``: one finite-number check, field validation by type."""

from dataclasses import dataclass
import math

from hydro_force_control import analysis
from hydro_force_control.algorithms import make_controller
from hydro_force_control.controller import ControllerParams
from hydro_force_control.hydraulics import ActuatorParams, QuasiStaticModel
from hydro_force_control.sim.plant import HydraulicPlant, PlantParams
from hydro_force_control.spec import check_field_ranges, check_finite, is_finite_number, param
import numpy as np
import pytest

GOOD = [0.5, 2, np.float64(0.25), np.float32(0.5), np.int64(3)]
BAD = [math.nan, math.inf, -math.inf, True, np.bool_(True), None, '1', [1.0], 10 ** 400]


def test_is_finite_number_takes_python_and_numpy_reals_only():
    assert is_finite_number(*GOOD) and is_finite_number()
    for bad in BAD:
        assert not is_finite_number(bad), bad
        assert not is_finite_number(1.0, bad), bad


def test_check_finite_returns_a_float_or_names_the_value():
    assert check_finite('x', np.int64(3)) == 3.0 and type(check_finite('x', 3)) is float
    with pytest.raises(ValueError, match=r'^gain must be a finite number, got nan$'):
        check_finite('gain', math.nan)


def _sites():
    """Every input check that used to be its own copy, as ``name -> accepts(value)``."""
    from hydro_force_control.ros.nodes.messages import finite
    plant = HydraulicPlant(PlantParams.preset('ideal', environment='free'))
    model = QuasiStaticModel()

    def accepts(call):
        def run(value):
            try:
                call(value)
            except ValueError:
                return False
            return True
        return run
    return {
        'spec.check_finite': accepts(lambda v: check_finite('v', v)),
        'analysis': accepts(lambda v: analysis.stability_condition(**dict(analysis.PAPER_RIG,
                                                                          M=v))),
        'baselines option': accepts(lambda v: make_controller(
            'pi', ControllerParams(), model, {'operating_force': v})),
        'plant.advance u': accepts(lambda v: plant.advance(v, 0.0)),
        'plant.advance duration': accepts(lambda v: plant.advance(0.0, v * 1e-3)
                                          if is_finite_number(v) else plant.advance(0.0, v)),
        'PlantParams field': accepts(lambda v: PlantParams(mass=v)),
        'ActuatorParams field': accepts(lambda v: ActuatorParams(Q=v * 1e-4)
                                        if is_finite_number(v) else ActuatorParams(Q=v)),
        'node messages.finite': lambda v: finite(v),
    }


def test_every_input_check_refuses_and_accepts_the_same_values():
    sites = _sites()
    for value in GOOD:
        assert {n for n, ok in sites.items() if not ok(value)} == set(), repr(value)
    for value in BAD:
        assert {n for n, ok in sites.items() if ok(value)} == set(), repr(value)


@dataclass(frozen=True)
class _Declared:
    ratio: float = param(0.5, 'a ratio', '1', 0.0, 1.0, lo_open=False)
    mass: float = param(1.0, 'a mass', 'kg')
    count: int = param(3, 'a count', '', 1, 10, lo_open=False)
    on: bool = param(True, 'a switch', '')
    kind: str = param('a', 'a kind', '', choices={'a': None, 'b': None})
    label: str = param('x', 'free text', '')

    def __post_init__(self):
        check_field_ranges(self)


@pytest.mark.parametrize('changes, message', [
    ({'ratio': 1.5}, 'ratio must be <= 1, got 1.5'),
    ({'ratio': -0.1}, 'ratio must be >= 0, got -0.1'),
    ({'mass': 0.0}, 'mass must be > 0 kg, got 0.0'),
    ({'mass': math.inf}, 'mass must be a finite number, got inf'),
    ({'count': 2.0}, 'count must be an integer, got 2.0'),
    ({'count': True}, 'count must be an integer, got True'),
    ({'count': 11}, 'count must be <= 10, got 11'),
    ({'on': 1}, 'on must be a bool, got 1'),
    ({'kind': 'c'}, "kind must be one of ('a', 'b'), got 'c'"),
    ({'kind': ['a']}, "kind must be one of ('a', 'b'), got ['a']"),
    ({'label': 3}, 'label must be a string, got 3'),
])
def test_fields_are_checked_by_the_type_of_their_default(changes, message):
    with pytest.raises(ValueError, match='^' + message.replace('(', r'\(').replace(')', r'\)')
                       .replace('[', r'\[').replace(']', r'\]') + '$'):
        _Declared(**changes)
    assert _Declared(ratio=1.0, count=np.int64(10), kind='b', label='y').count == 10
