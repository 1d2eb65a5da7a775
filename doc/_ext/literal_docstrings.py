"""Sphinx extension: render every autodoc docstring as literal text.

The cores' docstrings are plain text with math-like notation (|u_y|, W^+, x_k*), not reST:
read as reST, `|u_y|` is a substitution and `*` starts emphasis, which fail a `-W` build. So
each docstring becomes one literal block, shown exactly as written; nothing in the source
changes.
"""


def literal(app, what, name, obj, options, lines):
    """autodoc-process-docstring: replace the docstring lines by a literal block of them."""
    if not any(line.strip() for line in lines):
        return
    text = [line.rstrip() for line in lines]
    while text and not text[-1]:
        text.pop()
    lines[:] = ['::', ''] + [('    ' + line) if line else '' for line in text] + ['']


def setup(app):
    app.connect('autodoc-process-docstring', literal)
    return {'parallel_read_safe': True, 'parallel_write_safe': True}
