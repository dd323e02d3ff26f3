"""A small document model for reports, rendered to Markdown and to one HTML file.

A report is a title and a list of :class:`Section`; a section holds blocks:
Markdown paragraphs (``str``), :class:`Table`, :class:`Figure` and nested
sections. :func:`write_report` renders it into a folder::

    report/
        report.md          Markdown, figures linked from figures/
        report.html        one self-contained file: CSS inline, PNGs inlined as
                           base64 data URIs, no scripts, no external resources
        figures/<name>.png

The folder is written atomically: everything is rendered into a temporary
sibling folder, which then replaces the old folder as a whole (rename the old
one aside, rename the new one in, delete the old one). An error while
rendering leaves the previous report as it was and no staging folder behind.
(:func:`covins.outputs.atomic_directory` replaces files one by one inside an
existing folder, which would leave the figures of an older report beside the
new one; a report is replaced whole instead.)

Paragraphs are Markdown in ``report.md``; in the HTML they are rendered with
a deliberately small subset: blank-line separated paragraphs, ``- `` bullet
lists, ```code```, ``**bold**`` and ``*italic*``. Everything else is shown as
text (escaped with :func:`html.escape`), so no input can inject markup.

Numbers in table cells are formatted to four significant figures
(:func:`format_cell`); pass a string to choose another format.
"""

from __future__ import annotations

import base64
import html
import io
import numbers
import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from covins.outputs import swap_directory

__all__ = ["Table", "Figure", "Section", "new_figure", "format_cell", "write_report"]

DPI = 90
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


@dataclass(frozen=True)
class Table:
    """A table: a title, column headings, rows of cells, an optional note.

    Cells are strings or numbers (numbers are formatted by :func:`format_cell`).
    """

    title: str
    columns: tuple[str, ...]
    rows: tuple[tuple, ...]
    note: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "columns", tuple(str(c) for c in self.columns))
        object.__setattr__(self, "rows", tuple(tuple(r) for r in self.rows))
        for k, row in enumerate(self.rows):
            if len(row) != len(self.columns):
                raise ValueError(f"table {self.title!r}: row {k} has {len(row)} cells, "
                                 f"expected {len(self.columns)} (one per column)")


@dataclass(frozen=True)
class Figure:
    """A matplotlib figure, saved as ``figures/<name>.png``, with its caption.

    When another figure of the report already has the name, the file is
    ``<name>-2.png`` (and so on), so that sections can be combined freely.
    """

    name: str
    title: str
    figure: object   # matplotlib.figure.Figure

    def __post_init__(self) -> None:
        if not _NAME.match(self.name):
            raise ValueError(f"figure name {self.name!r}: expected letters, digits, '_', "
                             "'-' or '.' (it becomes a file name)")
        if not hasattr(self.figure, "savefig"):
            raise TypeError(f"figure {self.name!r}: expected a matplotlib Figure, got "
                            f"{type(self.figure).__name__}")


@dataclass(frozen=True)
class Section:
    """A titled part of a report.

    ``seed_ref`` names the seed figure or table the section corresponds to
    (printed under the title); ``folded`` sections are collapsed in the HTML
    (``<details>``), open in the Markdown.
    """

    title: str
    blocks: tuple
    seed_ref: str = ""
    folded: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "blocks", tuple(self.blocks))
        for k, block in enumerate(self.blocks):
            if not isinstance(block, (str, Table, Figure, Section)):
                raise TypeError(f"section {self.title!r}: block {k} is a "
                                f"{type(block).__name__}; expected str, Table, Figure or Section")


def new_figure(width: float = 8.0, height: float = 4.5):
    """A matplotlib Figure (inches) with constrained layout, outside pyplot.

    Figures made this way are not registered with pyplot, so they need no
    closing and drawing them never touches a GUI backend.
    """
    from matplotlib.figure import Figure as MplFigure

    return MplFigure(figsize=(width, height), layout="constrained")


def format_cell(value) -> str:
    """A table cell as text: numbers to 4 significant figures, None empty."""
    if value is None:
        return ""
    if isinstance(value, str):
        return value
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return f"{float(value):.4g}"
    return str(value)


def write_report(title: str, sections, folder, *, subtitle: str = "") -> Path:
    """Render ``sections`` into ``folder`` (report.md, report.html, figures/).

    Rendered in a temporary sibling folder first, which then replaces
    ``folder`` whole; on any error ``folder`` is left as it was. Returns the
    folder.
    """
    folder = Path(folder)
    sections = list(sections)
    for k, section in enumerate(sections):
        if not isinstance(section, Section):
            raise TypeError(f"report {title!r}: item {k} is a {type(section).__name__}; "
                            "expected Section")
    if folder.exists() and not folder.is_dir():
        raise NotADirectoryError(f"{folder} exists and is not a folder")
    folder.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{folder.name}.tmp-", dir=folder.parent))
    try:
        os.chmod(staging, 0o755)
        pngs = _save_figures(sections, staging / "figures")
        (staging / "report.md").write_text(_markdown(title, subtitle, sections, pngs), "utf-8")
        (staging / "report.html").write_text(_html(title, subtitle, sections, pngs), "utf-8")
        swap_directory(staging, folder)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return folder


def _walk(blocks):
    for block in blocks:
        yield block
        if isinstance(block, Section):
            yield from _walk(block.blocks)


def _save_figures(sections, folder: Path) -> dict[int, tuple[str, bytes]]:
    """Save every figure as PNG; id(figure block) -> (file stem, PNG bytes).

    A name used by two different figures (two reports' sections combined)
    gets a suffix, ``name-2``, for the second.
    """
    folder.mkdir()
    saved, taken = {}, set()
    for block in _walk(sections):
        if not isinstance(block, Figure) or id(block) in saved:
            continue
        stem, k = block.name, 1
        while stem in taken:
            k += 1
            stem = f"{block.name}-{k}"
        taken.add(stem)
        buf = io.BytesIO()
        block.figure.savefig(buf, format="png", dpi=DPI)
        saved[id(block)] = stem, buf.getvalue()
        (folder / f"{stem}.png").write_bytes(buf.getvalue())
    return saved


class _Numbers:
    """Running numbers of tables and figures, the same in both renderings."""

    def __init__(self) -> None:
        self.table = self.figure = 0

    def next_table(self) -> int:
        self.table += 1
        return self.table

    def next_figure(self) -> int:
        self.figure += 1
        return self.figure


def _numeric(text: str) -> bool:
    try:
        float(text.replace(",", ""))
        return True
    except ValueError:
        return False


def _right_aligned(table: Table) -> list[bool]:
    cells = [[format_cell(v) for v in row] for row in table.rows]
    return [bool(cells) and all(_numeric(r[c]) or r[c] in ("", "-") for r in cells)
            for c in range(len(table.columns))]


# --- Markdown --------------------------------------------------------------

def _md_cell(text: str) -> str:
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _markdown(title: str, subtitle: str, sections, pngs) -> str:
    lines = [f"# {title}", ""]
    if subtitle:
        lines += [subtitle, ""]
    numbers_ = _Numbers()
    for section in sections:
        _md_section(section, 2, lines, numbers_, pngs)
    return "\n".join(lines).rstrip() + "\n"


def _md_section(section: Section, level: int, lines: list, numbers_: _Numbers, pngs) -> None:
    lines += [f"{'#' * min(level, 6)} {section.title}", ""]
    if section.seed_ref:
        lines += [f"*Seed: {section.seed_ref}*", ""]
    for block in section.blocks:
        if isinstance(block, str):
            lines += [block.strip(), ""]
        elif isinstance(block, Section):
            _md_section(block, level + 1, lines, numbers_, pngs)
        elif isinstance(block, Figure):
            n = numbers_.next_figure()
            lines += [f"![{_md_cell(block.title)}](figures/{pngs[id(block)][0]}.png)", "",
                      f"*Figure {n}: {block.title}*", ""]
        else:
            n = numbers_.next_table()
            right = _right_aligned(block)
            lines += [f"**Table {n}: {block.title}**", "",
                      "| " + " | ".join(_md_cell(c) for c in block.columns) + " |",
                      "|" + "|".join("---:" if r else "---" for r in right) + "|"]
            lines += ["| " + " | ".join(_md_cell(format_cell(v)) for v in row) + " |"
                      for row in block.rows]
            lines.append("")
            if block.note:
                lines += [f"*{block.note.strip()}*", ""]


# --- HTML ------------------------------------------------------------------

_CSS = """
body { font-family: -apple-system, "Segoe UI", "DejaVu Sans", Arial, sans-serif;
       max-width: 1150px; margin: 1.5em auto; padding: 0 1em; color: #222;
       line-height: 1.45; }
h1 { border-bottom: 2px solid #335; padding-bottom: .2em; }
h2 { border-bottom: 1px solid #ccd; padding-bottom: .15em; margin-top: 1.8em; }
.subtitle { color: #555; margin-top: -.6em; }
.seed { color: #6a4b00; font-style: italic; margin-top: -.4em; }
nav { background: #f4f5f8; border: 1px solid #dde; padding: .5em 1.2em; }
nav ol { margin: .3em 0; }
.table { overflow-x: auto; max-width: 100%; }
table { border-collapse: collapse; margin: .4em 0 1em; font-size: .92em; }
caption { caption-side: top; text-align: left; font-weight: bold; padding: .3em 0; }
th, td { border: 1px solid #ccd; padding: .2em .55em; }
th { background: #eef0f5; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
tbody tr:nth-child(even) { background: #fafbfc; }
.note { color: #555; font-size: .9em; margin-top: -.6em; }
figure { margin: 1em 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { color: #444; font-size: .92em; }
details { border: 1px solid #dde; border-radius: 4px; padding: .2em .8em; margin: .5em 0; }
details > summary { cursor: pointer; font-weight: bold; padding: .2em 0; }
code { background: #f2f2f2; padding: 0 .2em; }
"""


def _inline(text: str) -> str:
    out = html.escape(text)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    out = re.sub(r"\*\*(\S(?:.*?\S)?)\*\*", r"<strong>\1</strong>", out)
    return re.sub(r"(?<![*\w])\*(\S(?:.*?\S)?)\*(?![*\w])", r"<em>\1</em>", out)


def _html_paragraphs(text: str) -> list[str]:
    out = []
    for para in re.split(r"\n\s*\n", text.strip()):
        lines = [ln.strip() for ln in para.splitlines() if ln.strip()]
        if lines and all(ln.startswith("- ") for ln in lines):
            out.append("<ul>" + "".join(f"<li>{_inline(ln[2:])}</li>" for ln in lines) + "</ul>")
        elif lines:
            out.append(f"<p>{_inline(' '.join(lines))}</p>")
    return out


def _html(title: str, subtitle: str, sections, pngs) -> str:
    parts = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
             f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style>", "</head>",
             "<body>", f"<h1>{html.escape(title)}</h1>"]
    if subtitle:
        parts.append(f'<p class="subtitle">{_inline(subtitle)}</p>')
    if len(sections) > 1:
        parts.append("<nav><strong>Contents</strong><ol>" + "".join(
            f'<li><a href="#s{k + 1}">{html.escape(s.title)}</a></li>'
            for k, s in enumerate(sections)) + "</ol></nav>")
    numbers_ = _Numbers()
    for k, section in enumerate(sections):
        _html_section(section, 2, parts, numbers_, pngs, f"s{k + 1}")
    parts += ["</body>", "</html>"]
    return "\n".join(parts) + "\n"


def _html_section(section: Section, level: int, parts: list, numbers_: _Numbers,
                  pngs, anchor: str) -> None:
    tag = f"h{min(level, 6)}"
    heading = html.escape(section.title)
    if section.folded:
        parts.append(f'<details id="{anchor}"><summary>{heading}</summary>')
    else:
        parts.append(f'<section id="{anchor}"><{tag}>{heading}</{tag}>')
    if section.seed_ref:
        parts.append(f'<p class="seed">Seed: {html.escape(section.seed_ref)}</p>')
    sub = 0
    for block in section.blocks:
        if isinstance(block, str):
            parts.extend(_html_paragraphs(block))
        elif isinstance(block, Section):
            sub += 1
            _html_section(block, level + 1, parts, numbers_, pngs, f"{anchor}-{sub}")
        elif isinstance(block, Figure):
            n = numbers_.next_figure()
            stem, png = pngs[id(block)]
            data = base64.b64encode(png).decode("ascii")
            parts.append(f'<figure><img src="data:image/png;base64,{data}" '
                         f'alt="{html.escape(block.title)}" data-name="{stem}">'
                         f"<figcaption>Figure {n}: {html.escape(block.title)}</figcaption>"
                         "</figure>")
        else:
            n = numbers_.next_table()
            right = _right_aligned(block)
            head = "".join(f"<th>{html.escape(c)}</th>" for c in block.columns)
            body = "".join(
                "<tr>" + "".join(
                    f'<td class="num">{html.escape(format_cell(v))}</td>' if r
                    else f"<td>{html.escape(format_cell(v))}</td>"
                    for v, r in zip(row, right)) + "</tr>"
                for row in block.rows)
            parts.append(f'<div class="table"><table><caption>Table {n}: '
                         f"{html.escape(block.title)}</caption><thead><tr>{head}</tr></thead>"
                         f"<tbody>{body}</tbody></table></div>")
            if block.note:
                parts.append(f'<p class="note">{_inline(block.note)}</p>')
    parts.append("</details>" if section.folded else "</section>")
