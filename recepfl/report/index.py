"""``index.html`` of a report: verdicts with their thresholds, what to do next, the figures (each with
what it shows and what to look for), the stepped-sine and loop-as-built sections, notes, provenance,
tables last."""

from __future__ import annotations

import html

from .exported import exported_section
from .figures_closedloop import loop_settings
from .figures_identify import identify_section
from .markup import MARKS, section, verdict_paragraph
from .study import EXTRA_FILES, KINDS, Study
from .verdicts import PAPER_ACCURATE_UP_TO, Verdict, _percent_list, _range_text, loop_as_built, next_step, stepped_sine_text

#: a table wider than this many columns with at most :data:`_TRANSPOSE_ROWS` rows is shown transposed
_TRANSPOSE_COLUMNS = 8
_TRANSPOSE_ROWS = 6


def _cell(value) -> str:
    """A table cell as a reader wants it: yes/no, 4–5 significant digits, – for NaN (no Python reprs)."""
    import numpy as np

    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (float, np.floating)):
        return "–" if not np.isfinite(value) else f"{value:.5g}"
    return str(value)


def table_html(table) -> str:
    """A DataFrame as an HTML table that fits the page: a wide table of a few rows is transposed,
    column names break at underscores."""
    esc = html.escape
    columns = [str(c) for c in table.columns]
    rows = [[_cell(v) for v in row] for row in table.itertuples(index=False)]
    if len(columns) > _TRANSPOSE_COLUMNS and len(rows) <= _TRANSPOSE_ROWS:
        body = "".join("<tr><th>" + esc(c).replace("_", "_<wbr>") + "</th>"
                       + "".join(f"<td>{esc(r[i])}</td>" for r in rows) + "</tr>" for i, c in enumerate(columns))
        return f"<table class='data transposed'>{body}</table>"
    head = "".join(f"<th>{esc(c).replace('_', '_<wbr>')}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{esc(v)}</td>" for v in r) + "</tr>" for r in rows)
    return f"<table class='data'><tr>{head}</tr>{body}</table>"


def render_index(study: Study, specs, tables, found: list[Verdict], notes: list[str], pdf: bool = True) -> str:
    """index.html: verdicts first, then tables and figures (PNG embedded by relative link, PDF linked)."""
    esc = html.escape
    mark = MARKS
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        "<title>recepfl report</title><style>",
        "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;line-height:1.4}",
        ".ok{color:#070}.bad{color:#b00}.none{color:#777}table{border-collapse:collapse;font-size:80%;max-width:100%}",
        "td,th{border:1px solid #ccc;padding:2px 5px;text-align:right;overflow-wrap:anywhere}img{max-width:100%}",
        "td.text{text-align:left}.next{background:#f4f7fb;border-left:4px solid #4a7;padding:.5em 1em}",
        "figure{margin:1.5em 0}figcaption{font-size:90%;color:#333}</style></head><body>",
        "<h1>recepfl report: receptance-based feedback linearisation</h1>",
        f"<p>Study folder <code>{esc(str(study.folder))}</code>.</p>",
        "<h2>Verdicts</h2><ul>",
    ]
    for v in found:
        cls, sym = mark[v.ok]
        parts.append(f"<li class='{cls}'><b>{sym} {esc(v.topic)}</b>: {esc(v.text)}</li>")
    parts.append("</ul>")
    step = next_step(study)
    if step:
        parts.append(f"<h2>What to do next</h2><p class='next'>{esc(step)}</p>")
    parts.append("<h2>Figures</h2>")
    for spec in specs:
        target = f"{spec.name}.pdf" if pdf else f"{spec.name}.png"
        parts.append(
            f"<figure id='{spec.name}'><a href='{target}'><img src='{spec.name}.png' alt='{esc(spec.title)}'>"
            f"</a><figcaption><b>{esc(spec.paper)} — {esc(spec.title)}.</b> {esc(spec.caption)}"
            + (f" (<a href='{spec.name}.pdf'>PDF</a>)" if pdf else "") + "</figcaption></figure>")
    if study.sweep is not None:
        parts += _stepped_sine_section(study)
    if study.nl is not None:
        parts += identify_section(study)
    if study.sim_loop is not None:
        parts += _loop_as_built_section(study)
    if study.files.get("controller") is not None:
        parts += exported_section(study)
    if notes:
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{esc(n)}</li>" for n in notes) + "</ul>")
    parts.append("<h2>Provenance</h2><ul>")
    for kind in (*KINDS, *EXTRA_FILES):
        f = study.files.get(kind)
        if f is not None:
            parts.append(f"<li><code>{kind}.h5</code>: {esc(str(f.attrs.get('command')))} "
                         f"({esc(str(f.attrs.get('created')))})</li>")
    parts.append("</ul><h2>Tables</h2>")
    for name, table in tables.items():
        parts.append(f"<h3>{esc(name.replace('_', ' '))} (<a href='{name}.csv'>CSV</a>)</h3>")
        parts.append(table_html(table))
    parts.append("</body></html>\n")
    return "\n".join(parts)


def _loop_as_built_section(study: Study) -> list[str]:
    """Index section: which cases of the loop as built saturate or diverge, the ζ shortfall, beside the paper."""
    esc = html.escape
    groups = loop_as_built(study)
    parts = ["<h2 id='loop_as_built'>The loop as built, beside the paper's Figure 13</h2>",
             f"<p>sim_loop.h5: {esc(loop_settings(study.sim_loop))} (<a href='#fig13_loop_as_built'>figure</a>, "
             "<a href='closed_loop_as_built_assigned_vs_achieved.csv'>table</a>). Shortfall = identified / assigned "
             "− 1 over the cases that neither saturated nor diverged; no pass/fail on the paper's thresholds.</p>",
             "<table class='loop_as_built'><tr><th>assigned f_n</th><th>saturated at ζ</th><th>diverged at ζ</th>"
             f"<th>ζ shortfall, ζ ≤ {100 * PAPER_ACCURATE_UP_TO:g} %</th>"
             f"<th>ζ shortfall, ζ &gt; {100 * PAPER_ACCURATE_UP_TO:g} %</th><th>f_n error</th></tr>"]
    for g in groups:
        cells = [f"{g['fn']:g} Hz", _percent_list(g["saturated"]), _percent_list(g["diverged"]),
                 _range_text(g["zeta_error_low"]), _range_text(g["zeta_error_high"]), _range_text(g["fn_error"])]
        parts.append("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in cells) + "</tr>")
    parts.append("</table>")
    parts += _hypotheses_table(study)
    return parts


def _hypotheses_table(study: Study) -> list[str]:
    """Each closed-loop run scored against the paper's Figure 13 observations (recepfl.hypotheses)."""
    from ..hypotheses import score, summary_of, verdict
    from .figures_closedloop import variants

    esc = html.escape
    runs = [(label, score(summary_of(sim))) for _, label, sim in variants(study)]
    parts = ["<h3>Hypotheses against the paper's Figure 13, point by point</h3>",
             "<p>Each run is a hypothesis about the paper's loop; an observation is <i>consistent</i> or "
             "<i>ruled out</i> by the stated threshold (recepfl/hypotheses.py). Consistency with a few qualitative "
             "statements does not show that a loop was the paper's; a single failed observation rules it out.</p>",
             "<table class='hypotheses'><tr><th>observation (paper, section 6)</th>"
             + "".join(f"<th>{esc(label)}</th>" for label, _ in runs) + "</tr>"]
    mark = {True: ("ok", "consistent"), False: ("bad", "ruled out"), None: ("none", "not judged")}
    for i, first in enumerate(runs[0][1] if runs else []):
        cells = []
        for _, scores in runs:
            cls, word = mark[scores[i].consistent]
            cells.append(f"<td class='text'><span class='{cls}'>{word}</span>: {esc(scores[i].evidence)}</td>")
        parts.append(f"<tr><td class='text'>{esc(first.key)} {esc(first.observation)}</td>{''.join(cells)}</tr>")
    parts.append("<tr><td class='text'><b>verdict</b></td>"
                 + "".join(f"<td class='text'><b>{esc(verdict(scores))}</b></td>" for _, scores in runs) + "</tr></table>")
    return parts


def _stepped_sine_section(study: Study) -> list[str]:
    """Index section: the time-domain check of the describing function, or why there is none."""
    esc = html.escape
    parts, loaded = section("stepped_sine", "Describing function against the time domain", stepped_sine_text, study,
                            none="No stepped-sine check: ")
    if loaded is None:
        return parts
    ok, text = loaded
    return parts + [verdict_paragraph(ok, f"{esc(text)} (<a href='#stepped_sine_check'>figure</a>, "
                                          "<a href='stepped_sine_check.csv'>table</a>)")]
