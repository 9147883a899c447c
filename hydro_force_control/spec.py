"""
Declarative parameter fields: one source of truth for defaults, ranges, units and docs.

Core dataclasses (``ActuatorParams``, ``ControllerParams``, ``PlantParams``) declare each field
with :func:`param`; the metadata validates values on construction and drives the ROS parameter
declarations and the README parameter tables.
"""

from dataclasses import field, fields
import math

INF = math.inf


def param(default, description, unit='', lo=0.0, hi=INF, lo_open=True, read_only=False):
    """
    Declare a dataclass field with the metadata that drives ROS parameters and docs.

    ``lo``/``hi`` bound a number (``lo`` exclusive when ``lo_open``); bool and str fields are
    only type-checked. ``read_only`` marks a node parameter fixed at start-up. The metadata is
    read by ``hydro_force_control.ros.parameters`` to declare node parameters and render the
    README tables.
    """
    return field(default=default, metadata={
        'description': description, 'unit': unit, 'min': lo, 'max': hi, 'min_open': lo_open,
        'read_only': read_only})


def check_field_ranges(obj):
    """
    Validate every field of a dataclass declared with :func:`param` against its range.

    Raises ``ValueError`` naming the field and the value.
    """
    for f in fields(obj):
        if 'min' not in f.metadata:
            continue
        value = getattr(obj, f.name)
        if isinstance(f.default, bool):
            if not isinstance(value, bool):
                raise ValueError(f'{f.name} must be a bool, got {value!r}')
            continue
        if isinstance(f.default, str):
            if not isinstance(value, str):
                raise ValueError(f'{f.name} must be a string, got {value!r}')
            continue
        check_finite(f.name, value)
        lo, hi = f.metadata['min'], f.metadata.get('max', INF)
        unit = f.metadata.get('unit', '')
        unit = f' {unit}' if unit not in ('', '1') else ''
        if f.metadata.get('min_open', True) and not value > lo:
            raise ValueError(f'{f.name} must be > {lo:g}{unit}, got {value!r}')
        if not value >= lo:
            raise ValueError(f'{f.name} must be >= {lo:g}{unit}, got {value!r}')
        if not value <= hi:
            raise ValueError(f'{f.name} must be <= {hi:g}{unit}, got {value!r}')


def check_finite(name, value):
    """Raise ``ValueError`` naming ``name`` unless ``value`` is a finite real number."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ValueError(f'{name} must be a finite number, got {value!r}')


def markdown_table(header, rows):
    """Return a markdown table: ``header`` (cell texts) and ``rows`` (sequences of cells)."""
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(str(c) for c in row) + ' |' for row in rows]
    return '\n'.join(lines)
