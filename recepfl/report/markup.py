"""HTML pieces shared by the sections of ``index.html``: a section's heading with its data (or why there
is none), and the ✔/✘ verdict paragraph."""

from __future__ import annotations

import html

#: a verdict's CSS class and mark
MARKS = {True: ("ok", "✔"), False: ("bad", "✘"), None: ("none", "–")}


def section(anchor: str, title: str, load, *args, none: str = "") -> tuple[list[str], object]:
    """The heading of an index section and what ``load(*args)`` returns, or, where it raises
    ``ValueError`` (the stage file is missing or says why not), the heading and a paragraph
    ``– {none}{why}.`` with ``None``."""
    parts = [f"<h2 id='{anchor}'>{html.escape(title)}</h2>"]
    try:
        return parts, load(*args)
    except ValueError as exc:
        return parts + [f"<p class='none'>– {html.escape(none + str(exc))}.</p>"], None


def verdict_paragraph(ok: bool | None, body_html: str) -> str:
    """A paragraph that leads with the verdict's mark: ``<p class='ok'><b>✔</b> …</p>``."""
    cls, sym = MARKS[ok]
    return f"<p class='{cls}'><b>{sym}</b> {body_html}</p>"
