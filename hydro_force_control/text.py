"""
Small text builders shared by the generated docs and the parameter descriptions (no ROS).

:func:`markdown_table` writes every markdown table of the README, the reports and the docs, so
they share one layout; :func:`one_of` words a list of choices (presets, environments) for a
description or a help text, so such text is built from the list it names.
"""

_RULES = {None: '---', 'left': ':---', 'right': '---:', 'center': ':---:'}


def markdown_table(header, rows, align=None):
    r"""
    Return a GitHub markdown table: ``| a | b |``, then the rule line, then one line per row.

    ``header`` and every row are sequences of cells, converted with ``str``; a ``|`` inside a
    cell is escaped (``\|``, shown as ``|``) so that it cannot split the cell, as in a
    ``|bias|`` column title. ``align`` is None (the renderer's default alignment, ``---``) or one
    entry per column of ``None``, ``'left'``, ``'right'`` or ``'center'``. Raises
    ``ValueError`` when a row or ``align`` has the wrong length.
    """
    header = _cells(header)
    align = [None] * len(header) if align is None else list(align)
    if len(align) != len(header):
        raise ValueError(f'align has {len(align)} entries for {len(header)} columns')
    unknown = [a for a in align if a not in _RULES]
    if unknown:
        raise ValueError(f'align entries must be None, left, right or center, got {unknown[0]!r}')
    lines = ['| ' + ' | '.join(header) + ' |', '|' + ''.join(_RULES[a] + '|' for a in align)]
    for row in rows:
        cells = _cells(row)
        if len(cells) != len(header):
            raise ValueError(f'row {cells!r} has {len(cells)} cells for {len(header)} columns')
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def _cells(row):
    return [str(c).replace('|', '\\|') for c in row]


def one_of(names, quote=False):
    """
    Return ``names`` as a choice in words: ``'a'``, ``'a or b'``, ``'a, b or c'``.

    ``quote`` puts each name in single quotes (``'a', 'b' or 'c'``).
    """
    names = [f"'{n}'" if quote else str(n) for n in names]
    if len(names) < 2:
        return ''.join(names)
    return ', '.join(names[:-1]) + ' or ' + names[-1]
