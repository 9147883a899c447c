"""
Declarative parameter fields: one source of truth for defaults, ranges, units and docs.

Core dataclasses (``ActuatorParams``, ``ControllerParams``, ``PlantParams``) declare each field
with :func:`param`; the metadata validates values on construction (:func:`check_field_ranges`)
and drives the ROS parameter declarations and the README parameter tables. The finite-number
check of every input (:func:`is_finite_number`, :func:`check_finite`) lives here too, so the
dataclasses, the analysis, the baselines, the plant and the nodes refuse the same values.
"""

from dataclasses import field, fields
import math
import numbers

INF = math.inf


def param(default, description, unit='', lo=0.0, hi=INF, lo_open=True, read_only=False,
          choices=None):
    """
    Declare a dataclass field with the metadata that drives ROS parameters and docs.

    ``lo``/``hi`` bound a number (``lo`` exclusive when ``lo_open``); ``choices`` (a container
    of names, e.g. a mapping whose keys are the names) lists the values a string field accepts.
    ``read_only`` marks a node parameter fixed at start-up. The metadata is read by
    ``hydro_force_control.ros.parameters`` to declare node parameters and render the README
    tables, and by :func:`check_field_ranges` to validate.
    """
    metadata = {'description': description, 'unit': unit, 'min': lo, 'max': hi,
                'min_open': lo_open, 'read_only': read_only}
    if choices is not None:
        metadata['choices'] = choices
    return field(default=default, metadata=metadata)


def check_field_ranges(obj):
    """
    Validate every field of a dataclass declared with :func:`param` against its declaration.

    The default's type sets the check: a bool must be a bool, a string one of ``choices`` (when
    declared), an int an integer and a float a finite number, both within ``[min, max]``
    (``min`` exclusive when ``min_open``). Raises ``ValueError`` naming the field and the value.
    """
    for f in fields(obj):
        if 'min' not in f.metadata:
            continue
        value = getattr(obj, f.name)
        md = f.metadata
        if isinstance(f.default, bool):
            if not isinstance(value, bool):
                raise ValueError(f'{f.name} must be a bool, got {value!r}')
            continue
        if isinstance(f.default, str):
            choices = md.get('choices')
            if not isinstance(value, str) or (choices is not None and value not in choices):
                listed = f' one of {tuple(choices)}' if choices is not None else ' a string'
                raise ValueError(f'{f.name} must be{listed}, got {value!r}')
            continue
        if isinstance(f.default, int) and not (isinstance(value, numbers.Integral)
                                               and not isinstance(value, bool)):
            raise ValueError(f'{f.name} must be an integer, got {value!r}')
        check_finite(f.name, value)
        lo, hi = md['min'], md.get('max', INF)
        unit = md.get('unit', '')
        unit = f' {unit}' if unit not in ('', '1') else ''
        if md.get('min_open', True) and not value > lo:
            raise ValueError(f'{f.name} must be > {lo:g}{unit}, got {value!r}')
        if not value >= lo:
            raise ValueError(f'{f.name} must be >= {lo:g}{unit}, got {value!r}')
        if not value <= hi:
            raise ValueError(f'{f.name} must be <= {hi:g}{unit}, got {value!r}')


def is_finite_number(*values):
    """
    Return True when every value is a finite real number (a bool is not a number here).

    Python and numpy ints and floats count (anything registered as ``numbers.Real``); NaN,
    infinities, ints too large for a float, strings and None do not.
    """
    for v in values:
        # A float first: the nodes call this once per message, and almost every value is one.
        if type(v) is float:
            if not math.isfinite(v):
                return False
        elif isinstance(v, bool) or not isinstance(v, numbers.Real):
            return False
        else:
            try:
                if not math.isfinite(v):
                    return False
            except OverflowError:   # an int beyond the float range has no float value
                return False
    return True


def check_finite(name, value):
    """Return ``value`` as a float; raise ``ValueError`` naming ``name`` unless it is finite."""
    if not is_finite_number(value):
        raise ValueError(f'{name} must be a finite number, got {value!r}')
    return float(value)
