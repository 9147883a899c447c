"""
Parameter declaration and validation of the nodes: :class:`ParameterGlue`.

Every node declares its rows of :mod:`hydro_force_control.ros.parameters` through
:class:`ParameterGlue`, which validates a whole candidate set (current values plus the change)
with the node's own builder, the same dataclass constructors the offline code uses, and hands
accepted changes to the node to apply at its next cycle boundary.

rclpy workaround (:func:`refuse_unknown_names`): rclpy's answer to setting an undeclared
parameter names none of them; ``test/ros/test_rclpy_workarounds.py`` reproduces that and
fails once rclpy names them.
"""

import difflib
import math

from hydro_force_control.ros.nodes.errors import ConfigError
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.exceptions import ParameterException


_PARAM_TYPES = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
                bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING}


def descriptor(spec):
    """Return the ParameterDescriptor of a ``ros.parameters.ParamSpec`` row."""
    unit = '' if spec.unit in ('', '1') else f' [{spec.unit}]'
    d = ParameterDescriptor(description=spec.description + unit, type=_PARAM_TYPES[spec.type],
                            read_only=spec.read_only)
    if spec.type is float and math.isnan(spec.default):
        pass    # "not set" (an algorithm option): no range can hold NaN; the builder checks it
    elif spec.type is float:
        # Open lower bounds cannot be expressed in a FloatingPointRange; the builder checks them.
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.min),
                                                     to_value=float(spec.max), step=0.0)]
        if spec.min_open:
            d.additional_constraints = f'> {spec.min:g}'
    elif spec.type is int:
        d.integer_range = [IntegerRange(from_value=int(max(spec.min, -2 ** 63)),
                                        to_value=int(min(spec.max, 2 ** 63 - 1)), step=1)]
    return d


class ParameterGlue:
    """
    Declare a node's parameter rows, validate changes atomically and queue accepted ones.

    ``build(values)`` takes ``{name: value}`` for every row and returns the node's configuration
    object, raising ``ValueError`` for invalid values; it runs at startup (raising
    :class:`ConfigError`) and for every runtime change (refusing it with the message). Accepted
    changes are kept in ``pending`` until the node calls :meth:`take_pending` at a cycle
    boundary.
    """

    def __init__(self, node, specs, build):
        self.node = node
        self.specs = {s.name: s for s in specs}
        self.values = {}
        for s in specs:
            try:
                p = node.declare_parameter(s.name, s.default, descriptor(s))
            except ParameterException as e:
                raise ConfigError(f'parameter {s.name}: {e}') from None
            self.values[s.name] = p.value
        for name, value in self.values.items():
            self._check_open(name, value)
        build = build if build is not None else dict
        self._build = build
        try:
            self.config = build(dict(self.values))
        except ValueError as e:
            raise ConfigError(f'invalid parameters: {e}') from None
        self.pending = None
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)
        refuse_unknown_names(node)

    def _check_open(self, name, value):
        s = self.specs[name]
        if s.type in (float, int) and s.min_open and not math.isnan(value) \
                and not value > s.min:
            raise ConfigError(f'parameter {name} must be > {s.min:g}, got {value!r}')

    def _on_set(self, params):
        # Validation only: the node's other declared parameters (use_sim_time, another glue's
        # rows) pass through; undeclared names never get here (refuse_unknown_names).
        candidate = dict(self.values)
        for p in params:
            if p.name not in self.specs:
                continue
            s = self.specs[p.name]
            value = p.value
            if s.type in (float, int) and isinstance(value, (int, float)) \
                    and not isinstance(value, bool):
                if not math.isfinite(value):
                    return SetParametersResult(successful=False,
                                               reason=f'{p.name} must be finite, got {value!r}')
                if s.min_open and not value > s.min:
                    return SetParametersResult(
                        successful=False, reason=f'{p.name} must be > {s.min:g}, got {value!r}')
            candidate[p.name] = value
        try:
            self._candidate_config = self._build(candidate)
        except (ValueError, TypeError) as e:
            return SetParametersResult(successful=False, reason=str(e))
        self._candidate_values = candidate
        return SetParametersResult(successful=True)

    def _post_set(self, params):
        if not any(p.name in self.specs for p in params):
            return
        self.values = self._candidate_values
        self.config = self._candidate_config
        self.pending = self.config

    def take_pending(self):
        """Return the configuration accepted since the last call, or None."""
        pending, self.pending = self.pending, None
        return pending


def refuse_unknown_names(node):
    """
    Make the node's set_parameters services refuse undeclared names with a reason naming them.

    rclpy answers a ``ros2 param set`` of an undeclared name with ``Invalid access to undeclared
    parameter(s): []`` (it formats an exhausted generator). The services' callbacks are wrapped
    once per node: a request naming undeclared parameters is refused with their names and the
    closest declared ones; declared names (also ROS's own, such as ``use_sim_time``) go to
    rclpy's callbacks unchanged.
    """
    if getattr(node, '_hfc_refuses_unknown_names', False):
        return
    node._hfc_refuses_unknown_names = True
    base = node.get_name() + '/'
    for srv in node.services:
        if srv.srv_name == base + 'set_parameters' and srv.srv_type is SetParameters:
            srv.callback = _guard_set_parameters(node, srv.callback)
        elif (srv.srv_name == base + 'set_parameters_atomically'
              and srv.srv_type is SetParametersAtomically):
            srv.callback = _guard_set_parameters_atomically(node, srv.callback)


def unknown_parameter_reason(node, name):
    """Return why ``name`` cannot be set on ``node``: not declared, and the closest names."""
    declared = node.list_parameters([], 0).names
    match = difflib.get_close_matches(name, declared, n=1)
    hint = f"; did you mean '{match[0]}'?" if match else ''
    return f"unknown parameter '{name}' of {node.get_fully_qualified_name()}{hint}"


def _guard_set_parameters(node, callback):
    def set_parameters(request, response):
        # One result per parameter, in order, as rclpy's own callback answers.
        for p in request.parameters:
            if node.has_parameter(p.name):
                one = SetParameters.Request(parameters=[p])
                response.results.extend(callback(one, SetParameters.Response()).results)
            else:
                response.results.append(SetParametersResult(
                    successful=False, reason=unknown_parameter_reason(node, p.name)))
        return response
    return set_parameters


def _guard_set_parameters_atomically(node, callback):
    def set_parameters_atomically(request, response):
        unknown = [p.name for p in request.parameters if not node.has_parameter(p.name)]
        if not unknown:
            return callback(request, response)
        response.result = SetParametersResult(
            successful=False, reason='; '.join(unknown_parameter_reason(node, n) for n in unknown))
        return response
    return set_parameters_atomically
