"""
YAML files read the way ROS reads parameters: ``1.0e4`` and ``5e5`` are floats (YAML 1.2).

PyYAML's SafeLoader follows YAML 1.1, where ``3.0e4`` is a string; rcl's parser (libyaml with
YAML 1.2 number rules) reads it as a double. Every file of the package (scenarios, params files,
bag sidecars) goes through :func:`load_yaml` or :func:`parse_yaml` so a value means the same
everywhere. No ROS import.
"""

from pathlib import Path
import re

import yaml


class _Loader(yaml.SafeLoader):
    """SafeLoader that reads ``1.0e4`` and ``5e5`` as floats (YAML 1.2), as ROS does."""


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                |[-+]?\.(?:inf|Inf|INF)
                |\.(?:nan|NaN|NAN))$""", re.X),
    list('-+0123456789.'))


def load_yaml(path):
    """Read a YAML mapping, with one-line ``ValueError`` messages for missing or bad files."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f'cannot read {path}: {exc.strerror}') from None
    try:
        data = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        raise ValueError(f'{path}: malformed YAML{where}') from None
    if not isinstance(data, dict):
        raise ValueError(f'{path}: expected a mapping at the top level')
    return data


def parse_yaml(text):
    """Return the YAML document ``text`` parsed with the float rules of :func:`load_yaml`."""
    return yaml.load(text, Loader=_Loader)


def load_study_file(path, required, quick=False):
    """
    Read a study's YAML file: a mapping with every key of ``required``.

    With ``quick`` its ``quick`` mapping replaces top-level keys (the reduced set of the
    command's ``--quick``). Raises a one-line ``ValueError`` naming a missing key.
    """
    spec = load_yaml(path)
    quick_spec = spec.pop('quick', {}) or {}
    if quick:
        spec.update(quick_spec)
    for key in required:
        if key not in spec:
            raise ValueError(f'{path}: missing key {key!r}')
    return spec
