"""A tiny document model (headings, paragraphs, lists, tables, figures) and three renderers.

The report's text is built once as a list of blocks and rendered to Markdown, self-contained HTML
(CSS inline, figures embedded as base64 PNG) and LaTeX (booktabs tables), so the three formats
always say the same thing. Text is plain Unicode; each renderer escapes it for its format.
"""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class Heading:
    level: int
    text: str


@dataclass(frozen=True)
class Para:
    text: str


@dataclass(frozen=True)
class Bullets:
    items: tuple[str, ...]


@dataclass(frozen=True)
class Table:
    """A table: ``header`` strings, ``rows`` of strings, ``align`` per column ("l" or "r")."""

    caption: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    align: str = ""
    label: str = ""
    notes: tuple[str, ...] = field(default_factory=tuple)
    group_first: bool = False
    """LaTeX: print a repeated first-column value once and leave space between the groups."""

    def column_align(self) -> str:
        return (self.align or "l" * len(self.header)).ljust(len(self.header), "l")


@dataclass(frozen=True)
class Figure:
    """A figure: ``png`` / ``pdf`` paths relative to the report directory."""

    title: str
    caption: str
    png: str
    pdf: str
    wide: bool = False
    """Drawn across both columns of a two-column paper (LaTeX ``figure*``)."""


# --- Markdown ----------------------------------------------------------------------------------
def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def render_markdown(blocks) -> str:
    """Markdown (GitHub flavour: pipe tables)."""
    out: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            out.append("#" * b.level + " " + b.text)
        elif isinstance(b, Para):
            out.append(b.text)
        elif isinstance(b, Bullets):
            out.append("\n".join(f"- {item}" for item in b.items))
        elif isinstance(b, Table):
            align = {"l": ":---", "r": "---:"}
            lines = [f"**{b.caption}**", "",
                     "| " + " | ".join(_md_cell(h) for h in b.header) + " |",
                     "| " + " | ".join(align[a] for a in b.column_align()) + " |"]
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in b.rows]
            if b.notes:
                lines += [""] + [f"*{n}*" for n in b.notes]
            out.append("\n".join(lines))
        elif isinstance(b, Figure):
            out.append(f"![{b.title}]({b.png})\n\n*{b.title}.* {b.caption} (vector: [{b.pdf}]({b.pdf}))")
    return "\n\n".join(out) + "\n"


# --- HTML --------------------------------------------------------------------------------------
CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;max-width:1000px;
margin:2em auto;padding:0 1em;color:#222;line-height:1.45}
h1,h2,h3{line-height:1.2}h1{border-bottom:2px solid #444;padding-bottom:.2em}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:.92em}
caption{caption-side:top;text-align:left;font-weight:600;padding-bottom:.3em}
th,td{padding:.25em .7em}thead th{border-top:2px solid #222;border-bottom:1px solid #222}
tbody tr:last-child td{border-bottom:2px solid #222}td.r,th.r{text-align:right}
figure{margin:1.5em 0}figure img{max-width:100%;height:auto;border:1px solid #ddd}
figcaption{font-size:.92em;color:#444}.note{font-size:.88em;color:#555}
""".strip()


def render_html(blocks, *, title: str, base_dir: Path) -> str:
    """One self-contained HTML page; figure PNGs under ``base_dir`` are embedded as base64."""
    esc = html.escape
    out = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
           f"<title>{esc(title)}</title>", f"<style>{CSS}</style>", "</head>", "<body>"]
    for b in blocks:
        if isinstance(b, Heading):
            out.append(f"<h{b.level}>{esc(b.text)}</h{b.level}>")
        elif isinstance(b, Para):
            out.append(f"<p>{esc(b.text)}</p>")
        elif isinstance(b, Bullets):
            out.append("<ul>" + "".join(f"<li>{esc(i)}</li>" for i in b.items) + "</ul>")
        elif isinstance(b, Table):
            al = b.column_align()
            head = "".join(f'<th class="{a}">{esc(h)}</th>' for h, a in zip(b.header, al))
            body = "".join("<tr>" + "".join(f'<td class="{a}">{esc(c)}</td>' for c, a in zip(row, al)) + "</tr>"
                           for row in b.rows)
            out.append(f"<table><caption>{esc(b.caption)}</caption><thead><tr>{head}</tr></thead>"
                       f"<tbody>{body}</tbody></table>")
            out += [f'<p class="note">{esc(n)}</p>' for n in b.notes]
        elif isinstance(b, Figure):
            data = base64.b64encode((base_dir / b.png).read_bytes()).decode("ascii")
            out.append(f'<figure><img alt="{esc(b.title)}" src="data:image/png;base64,{data}">'
                       f"<figcaption><b>{esc(b.title)}.</b> {esc(b.caption)}</figcaption></figure>")
    out += ["</body>", "</html>"]
    return "\n".join(out) + "\n"


# --- LaTeX -------------------------------------------------------------------------------------
_TEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}
_TEX_UNICODE = {"–": "--", "—": "---", "±": r"$\pm$", "≤": r"$\leq$", "≥": r"$\geq$", "×": r"$\times$",
                "√": r"$\surd$", "²": r"$^2$", "µ": r"$\mu$", "Δ": r"$\Delta$", "φ": r"$\phi$", "θ": r"$\theta$",
                "…": r"\ldots{}", "→": r"$\rightarrow$", "−": "-", "’": "'", "“": "``", "”": "''"}


_NUMBER = re.compile(r"(?<![\w.])(?:(?P<msign>[+-]?)(?P<mant>\d+(?:\.\d+)?)e(?P<esign>[+-])0*(?P<exp>\d+)\b"
                     r"|(?P<sign>[+-])(?=\d))")


def tex_escape(text: str) -> str:
    """Escape LaTeX specials and map the Unicode symbols the report uses to LaTeX.

    Numbers are typeset as numbers: a sign before a digit becomes a math sign (``-65.8`` ->
    ``$-$65.8``, not a hyphen) and ``7.629e-05`` becomes ``$7.629\\times10^{-5}$``.
    """
    text = str(text)
    out, pos = [], 0
    for m in _NUMBER.finditer(text):
        out.append(_escape_plain(text[pos:m.start()]))
        if m.group("sign"):
            out.append(f"${m.group('sign')}$")
        else:
            exp = ("-" if m.group("esign") == "-" else "") + m.group("exp")
            out.append(f"${m.group('msign')}{m.group('mant')}\\times10^{{{exp}}}$")
        pos = m.end()
    out.append(_escape_plain(text[pos:]))
    return "".join(out)


def _escape_plain(text: str) -> str:
    out = []
    for i, ch in enumerate(text):
        if ch == "/" and not text[i + 1:i + 2].isdigit():
            out.append("/\\allowbreak{}")      # long paths may break after a slash (not "6/20")
            continue
        if ch in _TEX_SPECIAL:
            out.append(_TEX_SPECIAL[ch])
        elif ch in _TEX_UNICODE:
            out.append(_TEX_UNICODE[ch])
        elif ord(ch) < 128:
            out.append(ch)
        else:
            out.append("?")
    return "".join(out)


def render_tex_table(t: Table, *, star: bool = True) -> str:
    """A booktabs table, ready to paste: ``table*`` (both columns of a two-column paper) by default.

    Needs ``\\usepackage{booktabs}``. The table keeps the document's font size (footnotesize, no
    scaling), so that its text matches the paper's other tables. ``star=False`` gives a plain
    ``table`` placed here if possible (the one-column report document).
    """
    env = "table*" if star else "table"
    lines = [f"\\begin{{{env}}}[{'tbp' if star else '!htbp'}]", r"\centering", r"\footnotesize", r"\setlength{\tabcolsep}{4pt}",
             f"\\caption{{{tex_escape(t.caption)}}}"]
    if t.label:
        lines.append(f"\\label{{{t.label}}}")
    lines += [f"\\begin{{tabular}}{{@{{}}{t.column_align()}@{{}}}}", r"\toprule",
              " & ".join(tex_escape(h) for h in t.header) + r" \\", r"\midrule"]
    previous = None
    for row in t.rows:
        cells = [tex_escape(c) for c in row]
        if t.group_first and cells:
            if cells[0] == previous:
                cells[0] = ""
            else:
                if previous is not None:
                    lines.append(r"\addlinespace")
                previous = cells[0]
        lines.append(" & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    if t.notes:
        lines += [r"\par\smallskip", r"\parbox{\linewidth}{\scriptsize " + " ".join(tex_escape(n) for n in t.notes) + "}"]
    lines.append(f"\\end{{{env}}}")
    return "\n".join(lines) + "\n"


def render_tex_figure(f: Figure, *, label: str = "") -> str:
    """A figure environment ready to paste into a two-column paper: ``figure*`` for a wide figure.

    The PDF is included at its own size (it was drawn at the column or text width).
    """
    env = "figure*" if f.wide else "figure"
    lines = [f"\\begin{{{env}}}[tbp]", r"\centering", f"\\includegraphics{{{f.pdf}}}",
             f"\\caption{{{tex_escape(f.caption)}}}"]
    if label:
        lines.append(f"\\label{{{label}}}")
    lines.append(f"\\end{{{env}}}")
    return "\n".join(lines) + "\n"


def render_tex(blocks, *, title: str) -> str:
    """A complete LaTeX document (article, booktabs, graphicx)."""
    out = [r"\documentclass[10pt]{article}", r"\usepackage[letterpaper,margin=0.6in]{geometry}", r"\usepackage{booktabs}",
           r"\usepackage{graphicx}", r"\usepackage[T1]{fontenc}", r"\usepackage{lmodern}",
           f"\\title{{{tex_escape(title)}}}", r"\author{}", r"\date{}", r"\begin{document}", r"\sloppy", r"\maketitle"]
    sections = {1: None, 2: "section", 3: "subsection", 4: "subsubsection"}
    for b in blocks:
        if isinstance(b, Heading):
            if sections.get(b.level):
                out.append(f"\\{sections[b.level]}*{{{tex_escape(b.text)}}}")
        elif isinstance(b, Para):
            out.append(tex_escape(b.text) + "\n")
        elif isinstance(b, Bullets):
            out.append(r"\begin{itemize}" + "".join(f"\n\\item {tex_escape(i)}" for i in b.items) + "\n\\end{itemize}")
        elif isinstance(b, Table):
            out.append(render_tex_table(b, star=False))
        elif isinstance(b, Figure):
            # Figures are drawn at their print size (3.5 in or 7.16 in wide): included unscaled (a
            # two-column paper puts the wide ones, ``Figure.wide``, in figure*).
            env = "figure"
            out.append("\n".join([f"\\begin{{{env}}}[!htbp]", r"\centering",
                                  f"\\includegraphics{{{b.pdf}}}",
                                  f"\\caption{{\\textbf{{{tex_escape(b.title)}.}} {tex_escape(b.caption)}}}",
                                  f"\\end{{{env}}}"]))
    out.append(r"\end{document}")
    return "\n".join(out) + "\n"
