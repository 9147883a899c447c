"""
The one marker syntax of generated text in README.md and docs/*.md.

A generated value or block sits between two HTML comments that GitHub does not render::

    the guard overshoots by <!-- gen compare.guard_overshoot_max_pct .0f -->13<!-- /gen --> %
    <!-- gen params -->
    | Parameter | Type | ... (a whole table)
    <!-- /gen -->

The opening comment holds a **key** and, for a value, a **format**:

- ``study.name`` is value ``name`` of ``docs/results/<study>.json`` (``study.results``);
- a key without a dot is a block: a table or a report rendered by a registered function
  (``tools.docs.blocks()``), from the code's declarations, ``bench/results.json`` or a
  study's JSON. A block's text starts and ends with a newline.

The format of a value is a list of words:

- a Python format spec (``.0f``, ``.2f``, ``.3g``, ``d``) or ``sci`` / ``sci1`` / ``sci2``
  (``1.9e6``: that many digits after the point, default 1);
- ``range``: a list of numbers shows as ``lo-hi``, one value when both ends format alike;
  a list without ``range`` shows its items joined by ``, ``;
- ``none=WORD``: what a null value (a quantity that does not exist, such as the settling time
  of a plateau that never settles) shows, ``_`` for a space (``none=never``). Without it a null
  value is an error, never a silent blank.

Strings show as they are (no format). Nothing here runs a study: the text of a marker is a pure
function of the committed JSON.
"""

from dataclasses import dataclass
import math
import re

OPEN = '<!-- gen '
CLOSE = '<!-- /gen -->'
_KEY = r'[a-z0-9_]+(?:\.[a-z0-9_]+)?|[a-z0-9][a-z0-9_-]*'
MARKER = re.compile(r'<!-- gen (' + _KEY + r')((?: (?!-->)[^ ]+)*) -->(.*?)<!-- /gen -->', re.S)
#: Marker syntaxes of earlier versions; none may remain.
OLD_SYNTAXES = (re.compile(r'<!-- /?fig[: ]'), re.compile(r'<!-- [a-z0-9_-]+:(start|end) -->'),
                re.compile(r'<!-- (BEGIN|END) GENERATED'))


@dataclass(frozen=True)
class Marker:
    """One marker pair: its key, format words, current text and position."""

    key: str
    spec: tuple
    text: str
    line: int
    start: int
    end: int

    @property
    def is_block(self):
        """Return whether this is a block (no dot in the key), not a study value."""
        return '.' not in self.key

    @property
    def study(self):
        """Return the study of a value key (the part before the dot)."""
        return self.key.split('.', 1)[0] if not self.is_block else None

    @property
    def name(self):
        """Return the value's name within its study (after the dot)."""
        return self.key.split('.', 1)[1] if not self.is_block else self.key


def parse(text):
    """Return the :class:`Marker` list of ``text``, in order (well-formed ones only)."""
    return [Marker(m.group(1), tuple(m.group(2).split()), m.group(3),
                   text.count('\n', 0, m.start()) + 1, m.start(), m.end())
            for m in MARKER.finditer(text)]


def errors(text):
    """Return the problems of the markers of ``text`` (empty when well formed)."""
    out = []
    for old in OLD_SYNTAXES:
        for m in old.finditer(text):
            out.append(f'line {text.count(chr(10), 0, m.start()) + 1}: marker of an old syntax '
                       f'{text[m.start():text.find("-->", m.start()) + 3]!r}; use {OPEN}KEY -->')
    pos = 0
    while True:
        i, j = text.find('<!-- gen', pos), text.find('<!-- /gen', pos)
        if i < 0 and j < 0:
            break
        if j >= 0 and (i < 0 or j < i):
            out.append(f'line {text.count(chr(10), 0, j) + 1}: {CLOSE} without an opening marker')
            pos = j + len(CLOSE)
            continue
        line = text.count('\n', 0, i) + 1
        m = MARKER.match(text, i)
        if not m:
            out.append(f'line {line}: malformed marker '
                       f'{text[i:text.find("-->", i) + 3]!r} (or no {CLOSE})')
            pos = i + 1
            continue
        inner = m.group(3)
        if '<!-- gen' in inner:
            out.append(f'line {line}: {m.group(1)} contains another marker')
        block = '.' not in m.group(1)
        if block and not (inner.startswith('\n') and inner.endswith('\n')):
            out.append(f'line {line}: block {m.group(1)} must start and end on its own line')
        if not block and inner != inner.strip():
            out.append(f'line {line}: {m.group(1)}: a value starts or ends with a space '
                       'or a newline')
        if not block:
            try:
                _spec(m.group(2).split())
            except ValueError as e:
                out.append(f'line {line}: {m.group(1)}: {e}')
        pos = m.end()
    return out


def _spec(words):
    """Return ``(format, range, none_text)`` of a value's format words; raise on a bad one."""
    fmt, span, none = None, False, None
    for w in words:
        if w == 'range':
            span = True
        elif w.startswith('none='):
            none = w[5:].replace('_', ' ')
        elif fmt is None:
            fmt = w
            for probe in (1.5, 1):
                try:
                    _number(probe, fmt)
                    break
                except (ValueError, TypeError):
                    pass
            else:
                raise ValueError(f'format {w!r} is neither a Python format spec nor sci/sci1/sci2')
        else:
            raise ValueError(f'two formats: {fmt!r} and {w!r}')
    return fmt, span, none


def sci(value, digits=1):
    """Return ``value`` as ``1.9e6`` (``digits`` after the point, no ``+`` or leading zero)."""
    mantissa, exponent = f'{value:.{digits}e}'.split('e')
    return f'{mantissa}e{int(exponent)}'


def _number(value, fmt):
    if fmt is None:
        return str(value)
    if fmt.startswith('sci'):
        digits = fmt[3:]
        if digits and not digits.isdigit():
            raise ValueError(fmt)
        return sci(value, int(digits) if digits else 1)
    if fmt == 'd' and isinstance(value, float) and value.is_integer():
        value = int(value)
    return format(value, fmt)


def format_value(value, words=()):
    """Return the text of ``value`` under the format ``words`` (see the module docstring)."""
    fmt, span, none = _spec(words)

    def one(v):
        if v is None or (isinstance(v, float) and math.isnan(v)):
            if none is None:
                raise ValueError('the value is null; say what it shows with none=WORD')
            return none
        if isinstance(v, bool):
            raise ValueError('a bool has no documented text; summarize it as a count or word')
        if isinstance(v, str):
            if fmt is not None:
                raise ValueError(f'a string takes no format, got {fmt!r}')
            return v
        if isinstance(v, (list, dict)):
            raise ValueError('a nested list or a dict is a block, not a value')
        return _number(v, fmt)

    if isinstance(value, list):
        if not value:
            raise ValueError('an empty list has no text')
        if span:
            nums = [v for v in value if v is not None]
            if not nums:
                return one(None)
            lo, hi = one(min(nums)), one(max(nums))
            return lo if lo == hi else f'{lo}-{hi}'
        return ', '.join(one(v) for v in value)
    if span:
        raise ValueError('range needs a list')
    return one(value)


def rewrite(text, resolve):
    """
    Return ``text`` with every marker's text replaced by ``resolve(marker)``.

    A block's text is put on lines of its own (a newline before and after).
    """
    out, pos = [], 0
    for m in parse(text):
        new = resolve(m)
        if m.is_block:
            new = '\n' + new.strip('\n') + '\n'
        out.append(text[pos:m.start])
        out.append(f'{OPEN}{m.key}{"".join(" " + w for w in m.spec)} -->{new}{CLOSE}')
        pos = m.end
    out.append(text[pos:])
    return ''.join(out)
