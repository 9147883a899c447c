"""
Strict start-up check of a node's ROS arguments: every parameter it is given must be its own.

rcl and rclpy accept a misspelled name (``proxy_mas``), a params file whose only block is for
another node (``controller_node:``), an empty or scalar params file, and a ``-p`` override for
another node, and silently run on defaults; a wrong-type value is dropped without a word when
another source sets the same parameter with a type rcl ranks higher (its value slots are bool,
integer, double, string: ``-p controller:proxy_mass:=abc`` loses to the file's ``8.0`` whatever
the order). On a hydraulic machine, running on defaults without knowing it is a safety fault.

:func:`check_arguments` reads the ``--ros-args`` sections of the command line as rcl does
(``--params-file``, ``-p [node:]name:=value``, ``-r [node:]__node:=`` and ``__ns:=`` remaps),
parses the params files and values with rcl's typing rules (below), and raises
:class:`ParamsError` with one line naming the key, its source and the closest valid name when a
key of a block that applies to the node, or an override that targets it, is not one of the
node's parameters or has another type. What applies to a node is what rclpy applies: a block
whose name, with ``/*`` read as one namespace level and ``/**`` as any number (rclpy's
``std::regex``), matches the node's fully qualified name (``controller``, ``/controller``,
``/**``, ``/**/controller``, ``/*``, ``/ns/controller`` for a node remapped into ``/ns``), and
``-p name:=v`` or ``-p <node>:name:=v`` with ``/<node>`` matching it. A params file without such
a block, an empty or scalar one, and a ``-p`` override for another node are errors too. ROS's
own parameters (``use_sim_time``, ``start_type_description_service``, ``qos_overrides.*``) are
accepted.

Types as rcl's YAML parser (``rcl_yaml_param_parser/src/parse.c``) gives them: a quoted scalar
(or ``!!str``) is a string; a plain one is a bool if it is one of ``y Y yes Yes YES true True
TRUE on On ON`` (or the ``n ... off`` set), else an integer if C ``strtol(s, 0)`` reads all of it
without overflow (``0x10``, ``010`` octal), else a double if it is ``.nan``/``.inf`` (any case
form rcl lists) or C ``strtod`` reads all of it without range error (``3.0e4``, ``5e5``,
``.5``), else a string (``1_000``, ``1e400``, ``~``). The C functions are the process's libc,
the ones rcl calls. An integer is not accepted for a double parameter: rclpy refuses it itself
(``InvalidParameterTypeException``), and rcl's integer slot beats a double given later for the
same name, so accepting it here could silently drop the later value.

No ROS imports: plain data in, one line out.
"""

import ctypes
import difflib
import re

import yaml

# ROS's own parameters of every rclpy node: name -> Python type (None: any type).
ROS_PARAMETERS = {'use_sim_time': bool, 'start_type_description_service': bool}
ROS_PARAMETER_PREFIXES = ('qos_overrides.',)

# rcl arguments that take a value (the next token), besides -p, --params-file and -r.
_VALUE_FLAGS = ('--log-level', '--log-config-file', '--log-file-name', '-e', '--enclave')

_TRUE = ('Y', 'y', 'yes', 'Yes', 'YES', 'true', 'True', 'TRUE', 'on', 'On', 'ON')
_FALSE = ('N', 'n', 'no', 'No', 'NO', 'false', 'False', 'FALSE', 'off', 'Off', 'OFF')
_SPECIAL_DOUBLES = {
    '.nan': float('nan'), '.NaN': float('nan'), '.NAN': float('nan'),
    '.inf': float('inf'), '.Inf': float('inf'), '.INF': float('inf'),
    '+.inf': float('inf'), '+.Inf': float('inf'), '+.INF': float('inf'),
    '-.inf': float('-inf'), '-.Inf': float('-inf'), '-.INF': float('-inf'),
}
_TYPE_NAMES = {bool: 'a bool', int: 'an integer', float: 'a double', str: 'a string',
               list: 'a list'}
_STR_TAG = 'tag:yaml.org,2002:str'
_IMPLICIT = 'tag:hydro_force_control,implicit'


class ParamsError(ValueError):
    """The node's ROS arguments give it a parameter it does not have, or of the wrong type."""


# --------------------------------------------------------------------------- rcl value typing
_libc = ctypes.CDLL(None, use_errno=True)
_strtol = _libc.strtol
_strtol.restype = ctypes.c_long
_strtol.argtypes = [ctypes.c_char_p, ctypes.POINTER(ctypes.c_void_p), ctypes.c_int]
_strtod = _libc.strtod
_strtod.restype = ctypes.c_double
_strtod.argtypes = [ctypes.c_char_p, ctypes.POINTER(ctypes.c_void_p)]


def _c_parse(function, text, *base):
    """Return ``function(text)`` when it reads all of ``text`` without a range error, else None."""
    raw = text.encode()
    if not raw or b'\0' in raw:
        return None
    buf = ctypes.create_string_buffer(raw)
    end = ctypes.c_void_p()
    ctypes.set_errno(0)
    value = function(buf, ctypes.byref(end), *base)
    if ctypes.get_errno() != 0 or end.value - ctypes.addressof(buf) != len(raw):
        return None
    return value


def scalar_value(text, quoted=False):
    """Return the value rcl gives a YAML scalar: bool, int, float or str (see the module doc)."""
    if quoted:
        return text
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    value = _c_parse(_strtol, text, 0)
    if value is not None:
        return int(value)
    if text in _SPECIAL_DOUBLES:
        return _SPECIAL_DOUBLES[text]
    value = _c_parse(_strtod, text)
    if value is not None:
        return float(value)
    return text


class _Composer(yaml.SafeLoader):
    """A YAML composer that marks implicit tags, so that an explicit ``!!str`` can be seen."""

    def resolve(self, kind, value, implicit):
        """Return the tag of an untagged node: a marker for scalars, the default otherwise."""
        if kind is yaml.ScalarNode:
            return _IMPLICIT
        return super().resolve(kind, value, implicit)


def _compose(text, where):
    loader = _Composer(text)
    try:
        return loader.get_single_node()
    except yaml.YAMLError as e:
        mark = getattr(e, 'problem_mark', None)
        at = f' at line {mark.line + 1}' if mark is not None else ''
        problem = getattr(e, 'problem', None) or 'malformed'
        raise ParamsError(f'{where}: malformed YAML{at}: {problem}') from None
    finally:
        loader.dispose()


def _node_value(node, what):
    """Return the rcl value of a YAML value node (a scalar or a list of scalars)."""
    if isinstance(node, yaml.ScalarNode):
        quoted = node.style in ("'", '"') or node.tag == _STR_TAG
        if not quoted and node.value == '':
            raise ParamsError(f'{what} has no value')
        return scalar_value(node.value, quoted)
    if isinstance(node, yaml.SequenceNode):
        if not all(isinstance(item, yaml.ScalarNode) for item in node.value):
            raise ParamsError(f'{what} is a nested list; parameters are scalars or flat lists')
        return [_node_value(item, what) for item in node.value]
    raise ParamsError(f'{what} is a mapping, not a parameter value')


# --------------------------------------------------------------------------- ROS arguments
class Override:
    """One ``-p [node:]name:=value`` rule: ``node`` is '' for a global one."""

    def __init__(self, text):
        self.text = text
        rule, sep, value = text.partition(':=')
        if not sep:
            raise ParamsError(f"-p override '{text}' is not [node:]name:=value")
        self.node, _, self.name = rule.rpartition(':')
        self.value_text = value

    @property
    def source(self):
        """Return how a message names this override."""
        return f"-p override '{self.text}'"


def ros_arguments(argv):
    """
    Return ``(sources, remaps)`` of the ``--ros-args`` sections of ``argv``.

    ``sources`` lists ``('file', path)`` and ``('override', Override)`` in command-line order;
    ``remaps`` lists the ``-r`` rules. A section runs to ``--`` or the end of the arguments.
    """
    sources, remaps = [], []
    inside = False
    tokens = list(argv[1:])
    i = 0
    while i < len(tokens):
        token = tokens[i]
        i += 1
        if token == '--ros-args':
            inside = True
            continue
        if not inside:
            continue
        if token == '--':
            inside = False
            continue
        nxt = tokens[i] if i < len(tokens) else None
        if token in ('-p', '--param') and nxt is not None:
            sources.append(('override', Override(nxt)))
            i += 1
        elif token == '--params-file' and nxt is not None:
            sources.append(('file', nxt))
            i += 1
        elif token in ('-r', '--remap') and nxt is not None:
            remaps.append(nxt)
            i += 1
        elif token in _VALUE_FLAGS:
            i += 1
    return sources, remaps


def node_fqn(name, remaps):
    """Return the fully qualified name of node ``name`` after ``__node``/``__ns`` remaps."""
    namespace = '/'
    new_name = None
    for rule in remaps:
        left, sep, value = rule.partition(':=')
        if not sep:
            continue
        target, _, key = left.rpartition(':')
        if target not in ('', name):
            continue
        # rcl uses the first rule that matches.
        if key == '__node' and new_name is None:
            new_name = value
        elif key == '__ns' and namespace == '/':
            namespace = value if value.startswith('/') else '/' + value
    namespace = namespace.rstrip('/') or ''
    return f'{namespace}/{new_name or name}'


def block_applies(block, fqn):
    """Return True when rclpy applies the params block named ``block`` to the node ``fqn``."""
    # rclpy's rule, literally: '/' prepended, "/*" -> "(/\w+)" (so "/**" -> "(/\w+)*"), then a
    # whole-string regex match. rcl has refused a name with other special characters already.
    key = block if block.startswith('/') else '/' + block
    try:
        return re.fullmatch(key.replace('/*', r'(/\w+)'), fqn) is not None
    except re.error:
        return False


# --------------------------------------------------------------------------- params files
def params_file_blocks(path):
    """
    Return the blocks of a params file: a list of ``(node name, [(parameter, value), ...])``.

    Node names are as rcl stores them (nested namespace keys joined with ``/``, a leading ``/``
    added); parameters of nested mappings are joined with ``.``. Raises :class:`ParamsError`
    for an unreadable, malformed, empty or non-mapping file and for a block without
    ``ros__parameters``.
    """
    where = f'params file {path}'
    try:
        with open(path) as f:
            text = f.read()
    except OSError as e:
        raise ParamsError(f'cannot read {where}: {e.strerror}') from None
    root = _compose(text, where)
    if root is None:
        raise ParamsError(f"{where} is empty: expected '<node>: ros__parameters:' blocks")
    if not isinstance(root, yaml.MappingNode):
        kind = 'a list' if isinstance(root, yaml.SequenceNode) else f'the scalar {root.value!r}'
        raise ParamsError(f"{where}: expected a mapping of node names to 'ros__parameters:' "
                          f'blocks at the top level, got {kind}')
    blocks = []
    _walk_namespace(root, [], where, blocks)
    if not blocks:
        raise ParamsError(f"{where} has no 'ros__parameters:' block")
    return blocks


def _walk_namespace(mapping, names, where, blocks):
    for key_node, value in mapping.value:
        key = _key(key_node, where)
        if key == 'ros__parameters':
            if not names:
                raise ParamsError(f"{where}: 'ros__parameters' at the top level; it goes under a "
                                  'node name')
            node = '/' + '/'.join(n.strip('/') for n in names)
            if not isinstance(value, yaml.MappingNode):
                raise ParamsError(f"{where}: 'ros__parameters' of '{node}' must be a mapping of "
                                  'parameter names to values')
            params = []
            _flatten(value, '', where, node, params)
            blocks.append((node, params))
        elif isinstance(value, yaml.MappingNode):
            _walk_namespace(value, names + [key], where, blocks)
        else:
            path = '/'.join(names + [key])
            raise ParamsError(f"{where}: expected 'ros__parameters:' under '{path}', got a "
                              'value')


def _flatten(mapping, prefix, where, node, params):
    for key_node, value in mapping.value:
        name = prefix + _key(key_node, where)
        if isinstance(value, yaml.MappingNode):
            if not value.value:
                raise ParamsError(f"parameter '{name}' in {where} (block '{node}') is an empty "
                                  'mapping, not a value')
            _flatten(value, name + '.', where, node, params)
        else:
            params.append((name, _node_value(
                value, f"parameter '{name}' in {where} (block '{node}')")))


def _key(node, where):
    if not isinstance(node, yaml.ScalarNode) or node.value == '':
        line = node.start_mark.line + 1
        raise ParamsError(f'{where}: a key at line {line} is not a name')
    return node.value


# --------------------------------------------------------------------------- the check
def check_arguments(argv, node_name, specs):
    """
    Raise :class:`ParamsError` unless every parameter ``argv`` gives node ``node_name`` is valid.

    ``argv`` is the process's command line (``sys.argv``: only the ``--ros-args`` sections are
    read); ``specs`` are the node's :class:`~hydro_force_control.ros.parameters.ParamSpec` rows.
    The message is one line: the first problem (and how many more there are).
    """
    sources, remaps = ros_arguments(argv)
    fqn = node_fqn(node_name, remaps)
    types = {s.name: s.type for s in specs}
    problems = []
    for kind, source in sources:
        if kind == 'file':
            problems += _check_file(source, fqn, types)
        else:
            problems += _check_override(source, fqn, types)
    if problems:
        more = f' (and {len(problems) - 1} more problem(s))' if len(problems) > 1 else ''
        raise ParamsError(problems[0] + more)


def _check_file(path, fqn, types):
    try:
        blocks = params_file_blocks(path)
    except ParamsError as e:
        return [str(e)]
    mine = [(node, params) for node, params in blocks if block_applies(node, fqn)]
    if not mine:
        others = sorted({node for node, _ in blocks})
        which = (f"block '{others[0]}' is for another node" if len(others) == 1 else
                 'blocks ' + ', '.join(f"'{n}'" for n in others) + ' are for other nodes')
        close = [n for n in others
                 if difflib.get_close_matches(n.rsplit('/', 1)[-1], [fqn.rsplit('/', 1)[-1]])]
        guess = (f"; did you mean '{fqn}'?" if close
                 else '; is it the params file of another node?')
        return [f'params file {path} has no block for node {fqn}: its {which}{guess}']
    problems = []
    for node, params in mine:
        for name, value in params:
            problem = _check_parameter(name, value, f"params file {path} (block '{node}')",
                                       types)
            if problem:
                problems.append(problem)
    return problems


def _check_override(override, fqn, types):
    if override.node and not block_applies(override.node, fqn):
        return [f'{override.source} is for node /{override.node}, not this node {fqn}'
                + _closest(override.node, [fqn.rsplit('/', 1)[-1]],
                           '; is it meant for another node?')]
    try:
        value = _override_value(override)
    except ParamsError as e:
        return [str(e)]
    problem = _check_parameter(override.name, value, override.source, types)
    return [problem] if problem else []


def _override_value(override):
    root = _compose(override.value_text, override.source)
    if root is None:
        raise ParamsError(f'{override.source} has no value')
    return _node_value(root, override.source)


def _check_parameter(name, value, source, types):
    """Return the problem with parameter ``name`` = ``value`` from ``source``, or ''."""
    if name in types:
        expected = types[name]
    elif name in ROS_PARAMETERS:
        expected = ROS_PARAMETERS[name]
    elif name.startswith(ROS_PARAMETER_PREFIXES):
        return ''
    else:
        return (f"unknown parameter '{name}' in {source}"
                + _closest(name, list(types) + list(ROS_PARAMETERS),
                           '; no parameter of the node has a similar name'))
    got = type(value)
    if got is expected:
        return ''
    hint = ''
    if expected is float and got is int:
        hint = f': write {value}.0'
    return (f"parameter '{name}' in {source} is {_TYPE_NAMES[got]} ({value!r}); it is "
            f'{_TYPE_NAMES[expected]}{hint}')


def _closest(name, candidates, otherwise):
    """Return "; did you mean 'x'?" for the closest of ``candidates`` or ``otherwise``."""
    match = difflib.get_close_matches(name, candidates, n=1)
    return f"; did you mean '{match[0]}'?" if match else otherwise
