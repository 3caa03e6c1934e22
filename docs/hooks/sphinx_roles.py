"""mkdocs hook: render the Sphinx roles of the docstrings (``:class:`~mecjax.State```).

The docstrings use Sphinx-style roles, which mkdocstrings' Google parser
leaves as text (``:class:<code>~mecjax.State</code>``). This hook turns each
into an optional cross-reference that mkdocs-autorefs resolves when the
target is documented on some page (and leaves as plain code otherwise); a
leading ``~`` shows only the last component of the name, as in Sphinx. A
relative name (``:mod:`.options```, resolved by Sphinx against the current
module) is shown as plain code without the dot: the hook does not know the
module it was written in.
"""

from __future__ import annotations

import html
import re

_ROLE = re.compile(r":(?:class|func|meth|mod|data|attr|obj|exc):<code>(~?)(\.?)([A-Za-z_][\w.]*)</code>")


def _replace(match: re.Match) -> str:
    tilde, relative, name = match.group(1), match.group(2), match.group(3)
    title = name.rsplit(".", 1)[-1] if tilde else name
    if relative or "." not in name:
        return f"<code>{html.escape(title)}</code>"
    return f'<autoref identifier="{html.escape(name)}" optional><code>{html.escape(title)}</code></autoref>'


def on_page_content(html_text, page, config, files):
    """Rewrite the roles in a page's HTML (before autorefs resolves the references)."""
    return _ROLE.sub(_replace, html_text)
