"""
paramcheck reads values, blocks and node names as rcl and rclpy do (rcl itself is the oracle).

Each corpus goes once through rcl (``--ros-args`` of a fresh context, the overrides an rclpy node
of that context receives) and once through :mod:`hydro_force_control.ros.paramcheck`; the type
and value of every parameter, and which blocks apply to which node, must agree.
"""

import math

from hydro_force_control.ros import paramcheck
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

pytestmark = pytest.mark.ros

# Plain YAML scalars across rcl's rules: bools, strtol (base 0) integers, strtod doubles and
# their range errors, the special doubles, and what stays a string.
PLAIN = ['true', 'True', 'TRUE', 'yes', 'Yes', 'on', 'ON', 'y', 'Y', 'false', 'no', 'off', 'n',
         'N', 'tRue', '0', '-7', '+7', '0x1F', '-0x10', '010', '08', '9223372036854775807',
         '9223372036854775808', '-9223372036854775809', '1.5', '-2.', '.5', '3e4', '3.0e4',
         '5E-3', '1e400', '1e-400', '1e-310', '0x1p3', '.nan', '.NaN', '.inf', '-.Inf',
         '+.INF', 'nan', 'inf', '-infinity', '-.nan', '1_000', '~', 'null', 'abc', '8.0.1',
         '1,5', '0o17', '0b101']
QUOTED = ["'8.0'", '"true"', "'0x10'", '"abc"', "''"]
TYPES = {Parameter.Type.BOOL: bool, Parameter.Type.INTEGER: int, Parameter.Type.DOUBLE: float,
         Parameter.Type.STRING: str, Parameter.Type.DOUBLE_ARRAY: list,
         Parameter.Type.INTEGER_ARRAY: list, Parameter.Type.STRING_ARRAY: list,
         Parameter.Type.BOOL_ARRAY: list}


def rcl_overrides(ros_args, node_name='probe', namespace=None):
    """Return ``{name: value}`` rclpy gives node ``node_name`` for ``ros_args``."""
    context = Context()
    rclpy.init(context=context, args=['probe', '--ros-args', *ros_args])
    try:
        node = Node(node_name, namespace=namespace, context=context,
                    start_parameter_services=False, enable_rosout=False)
        try:
            return {name: (TYPES[p.type_], p.value) for name, p in
                    node._parameter_overrides.items() if p.type_ in TYPES}
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def same(ours, theirs):
    """Return True when two (type, value) pairs are equal (NaN equal to NaN)."""
    (t1, v1), (t2, v2) = ours, theirs
    if t1 is not t2:
        return False
    if t1 is float and math.isnan(v1):
        return math.isnan(v2)
    return list(v1) == list(v2) if t1 is list else v1 == v2


def test_p_override_values_are_typed_as_rcl_types_them():
    texts = PLAIN + QUOTED + ['[1.0, 2.5]', '[1, 2]', "['a', 'b']", '[true, false]']
    args = []
    for i, text in enumerate(texts):
        args += ['-p', f'v{i}:={text}']
    theirs = rcl_overrides(args)
    for i, text in enumerate(texts):
        value = paramcheck._override_value(paramcheck.Override(f'v{i}:={text}'))
        ours = (list if isinstance(value, list) else type(value), value)
        assert same(ours, theirs[f'v{i}']), (text, ours, theirs[f'v{i}'])


def test_params_file_values_and_nesting_are_read_as_rcl_reads_them(tmp_path):
    lines = [f'  v{i}: {text}' for i, text in enumerate(PLAIN + QUOTED)]
    lines += ['  tagged: !!str 3', '  group:', '    inner: 2.5', '    deeper:', '      x: 1']
    path = tmp_path / 'p.yaml'
    path.write_text('probe:\n ros__parameters:\n' + '\n'.join(' ' + ln for ln in lines) + '\n')
    theirs = rcl_overrides(['--params-file', str(path)])
    [(node, params)] = paramcheck.params_file_blocks(path)
    assert node == '/probe'
    ours = {name: (type(v), v) for name, v in params}
    assert set(ours) == set(theirs)
    for name in ours:
        assert same(ours[name], theirs[name]), (name, ours[name], theirs[name])


@pytest.mark.parametrize('key, fqn', [
    ('probe', '/probe'), ('/probe', '/probe'), ('/**', '/probe'), ('/**', '/ns/probe'),
    ('/*', '/probe'), ('/*', '/ns/probe'), ('/**/probe', '/probe'), ('/**/probe', '/a/b/probe'),
    ('/*/probe', '/probe'), ('/*/probe', '/ns/probe'), ('/ns/probe', '/ns/probe'),
    ('/ns/probe', '/probe'), ('probe', '/ns/probe'), ('/ns/*', '/ns/probe'), ('other', '/probe'),
])
def test_blocks_apply_to_the_nodes_rclpy_applies_them_to(tmp_path, key, fqn):
    path = tmp_path / 'p.yaml'
    path.write_text(f'{key}:\n  ros__parameters:\n    marker: 1\n')
    namespace, name = fqn.rsplit('/', 1)
    applied = 'marker' in rcl_overrides(['--params-file', str(path)], name, namespace or '/')
    assert paramcheck.block_applies(key, fqn) == applied


@pytest.mark.parametrize('remaps, fqn', [
    ([], '/probe'), (['__node:=other'], '/other'), (['probe:__node:=other'], '/other'),
    (['elsewhere:__node:=other'], '/probe'), (['__ns:=/rig1'], '/rig1/probe'),
    (['__ns:=/rig1', '__node:=x'], '/rig1/x'),
])
def test_node_name_after_remaps_is_the_name_rclpy_gives_the_node(remaps, fqn):
    args = ['probe', '--ros-args']
    for rule in remaps:
        args += ['-r', rule]
    context = Context()
    rclpy.init(context=context, args=args)
    try:
        node = Node('probe', context=context, start_parameter_services=False,
                    enable_rosout=False)
        assert node.get_fully_qualified_name() == fqn
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    _, parsed = paramcheck.ros_arguments(args)
    assert paramcheck.node_fqn('probe', parsed) == fqn
