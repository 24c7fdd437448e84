"""Text that reaches the viewer's panels, made inert.

viser's Markdown panels render raw HTML (``<iframe srcdoc=...>``, ``<img onerror=...>``: script in every
connected browser, and with ``view.share=true`` in everybody's) and turn ``![x](path)`` into a read of a
file on the server. Every text the viewer did not write itself (queries, goal texts, labels, file names,
error messages) goes through :func:`md_text` before it is put into a Markdown panel, and through
:func:`clean` before any other component (labels, dropdowns): it is then shown literally, character for
character.
"""

from __future__ import annotations

import unicodedata

#: ASCII punctuation that Markdown (CommonMark + GFM) gives a meaning; a backslash makes each one literal
_MD_PUNCT = frozenset("\\`*_{}[]()#+-.!|~:")
#: characters that could open HTML; written as character references, which Markdown shows as the character
_ENTITIES = {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}


def clean(text: object) -> str:
    """``str(text)`` that can be sent to a browser: lone surrogates (not UTF-8 encodable) written as ``\\udXXX``
    escapes, control and format characters (newlines, bidi overrides, zero-width joiners) as spaces."""
    s = str(text).encode("utf-8", "backslashreplace").decode("utf-8")
    return "".join(" " if unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp") else c for c in s)


def md_text(text: object) -> str:
    """``text`` for a viser Markdown panel: :func:`clean`, then every HTML-opening character as a character
    reference and every Markdown punctuation character backslash-escaped, so the panel shows it literally
    (no element, no link, no image, no emphasis)."""
    return "".join(_ENTITIES.get(c) or (f"\\{c}" if c in _MD_PUNCT else c) for c in clean(text))


def one_line(e: BaseException) -> str:
    """An exception as one line for a panel: a UserError's own message, anything else its type, message and
    where it was raised (:func:`pipeline.errors.describe`)."""
    from pipeline.errors import UserError, describe

    msg = " ".join(str(e).split()) if isinstance(e, UserError) else describe(e)
    return msg or type(e).__name__
