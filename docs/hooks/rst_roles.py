"""mkdocs hook: the package's docstrings use Sphinx roles (``:class:`Robot```, ``:func:`~a.b```),
which Markdown renders as the role's name followed by the code; this hook drops the role name
from the rendered API pages (and a leading ``~``), leaving the code span."""

from __future__ import annotations

import re

_ROLE = re.compile(r":(?:class|func|meth|mod|attr|data|exc|obj):<code>~?")


def on_page_content(html: str, page, config, files):
    if not page.file.src_uri.startswith("api/"):
        return html
    return _ROLE.sub("<code>", html)
