"""Rendering a :class:`~wpsim.report.model.Report` as a self-contained HTML page and as
GitHub-flavoured Markdown.

HTML: one file with its stylesheet inline, no script, no external font or link; figures are
``<img>`` elements with paths relative to the page (``figures/<stem>.png``) and a link to the SVG,
so the page opens from disk without a network. Every string of the report passes through
:func:`html.escape` (the template's own markup is the only unescaped text).

Markdown: pipe tables, relative image links, fenced code blocks; text is escaped so that a name
read from a log is shown literally (no emphasis, links or HTML).
"""

from __future__ import annotations

import html
import re
from string import Template

from wpsim.report.model import FigureRef, Preformatted, Report, Section, Table

__all__ = ["FIGURE_DIR", "md_escape", "to_html", "to_markdown"]

#: Folder of the figures, relative to the report's index.html and README.md.
FIGURE_DIR = "figures"

_CSS = """
body { font: 15px/1.5 -apple-system, "Segoe UI", "DejaVu Sans", Helvetica, Arial, sans-serif;
  color: #1f2328; max-width: 1040px; margin: 0 auto; padding: 24px 28px 64px; }
h1 { font-size: 1.7em; border-bottom: 1px solid #d0d7de; padding-bottom: .3em; }
h2 { font-size: 1.3em; margin-top: 2em; border-bottom: 1px solid #d0d7de; padding-bottom: .2em; }
h3 { font-size: 1.05em; margin: 1.6em 0 .3em; }
table { border-collapse: collapse; margin: 12px 0; font-size: 13px; }
th, td { border: 1px solid #d0d7de; padding: 4px 9px; }
th { background: #f6f8fa; }
td.r, th.r { text-align: right; font-variant-numeric: tabular-nums; }
caption { caption-side: bottom; text-align: left; font-size: 12.5px; color: #57606a;
  padding-top: 6px; }
figure { margin: 18px 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #eaeef2; }
figcaption { font-size: 12.5px; color: #57606a; }
pre { background: #f6f8fa; padding: 8px 12px; font-size: 12.5px; border-radius: 6px;
  white-space: pre-wrap; overflow-wrap: anywhere; }
details { margin: 8px 0; font-size: 13px; }
code { font-family: ui-monospace, "DejaVu Sans Mono", Menlo, Consolas, monospace; }
.missing { background: #fff8c5; border: 1px solid #d4a72c; padding: 8px 12px;
  border-radius: 6px; margin: 10px 0; }
.glance { background: #f6f8fa; border: 1px solid #d0d7de; padding: 8px 14px;
  border-radius: 6px; margin: 12px 0; }
.toc { font-size: 14px; }
.small { font-size: 12.5px; color: #57606a; }
"""

_PAGE = Template(
    """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>$title</title>
<style>$css</style>
</head>
<body>
<h1>$title</h1>
$glance
$summary
<nav class="toc"><strong>Contents</strong><ol>
$toc
</ol></nav>
$sections
$repro
</body>
</html>
"""
)


def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


_CODE = re.compile(r"`([^`]+)`")


def _t(text: object) -> str:
    """Escaped text, with `backtick spans` shown as code (the span's content is escaped too)."""
    return _CODE.sub(r"<code>\1</code>", _e(text))


def _id(key: str) -> str:
    """An HTML id made only of safe characters."""
    return re.sub(r"[^A-Za-z0-9_-]", "-", key) or "x"


def _html_table(t: Table) -> str:
    align = t.align.ljust(len(t.header), "l")
    head = "".join(
        f'<th class="{"r" if a == "r" else "l"}">{_e(h)}</th>'
        for h, a in zip(t.header, align, strict=False)
    )
    body = "\n".join(
        "<tr>"
        + "".join(
            f'<td class="{"r" if a == "r" else "l"}">{_e(c)}</td>'
            for c, a in zip(row, align, strict=False)
        )
        + "</tr>"
        for row in t.rows
    )
    ident = f' id="{_id("table-" + t.key)}"' if t.key else ""
    caption = f"<caption>{_t(t.caption)}</caption>" if t.caption else ""
    title = f"<h3>{_e(t.title)}</h3>\n" if t.title else ""
    return (
        f"{title}<table{ident}>{caption}\n<thead><tr>{head}</tr></thead>\n"
        f"<tbody>\n{body}\n</tbody></table>"
    )


def _html_figure(f: FigureRef) -> str:
    png = f"{FIGURE_DIR}/{f.stem}.png"
    svg = f"{FIGURE_DIR}/{f.stem}.svg"
    return (
        f'<figure id="{_id("fig-" + f.stem)}"><a href="{_e(svg)}"><img src="{_e(png)}" '
        f'alt="{_e(f.alt)}"></a>\n<figcaption>{_t(f.caption)} '
        f'<a href="{_e(svg)}">SVG</a></figcaption></figure>'
    )


def _html_missing(items: tuple[str, ...]) -> str:
    if not items:
        return ""
    lis = "".join(f"<li>{_t(m)}</li>" for m in items)
    return f'<div class="missing"><strong>Missing:</strong><ul>{lis}</ul></div>'


def _html_glance(items: tuple[str, ...]) -> str:
    if not items:
        return ""
    lis = "".join(f"<li>{_t(m)}</li>" for m in items)
    return f'<div class="glance"><strong>At a glance</strong><ul>{lis}</ul></div>'


def _html_block(b: Preformatted) -> str:
    return f"<p><strong>{_e(b.title)}</strong></p>\n<pre><code>{_e(b.text)}</code></pre>"


def _html_section(s: Section) -> str:
    parts = [f'<section id="{_id(s.key)}">', f"<h2>{_e(s.title)}</h2>"]
    parts.append(_html_missing(s.missing))
    parts += [f"<p>{_t(p)}</p>" for p in s.paragraphs]
    parts += [_html_table(t) for t in s.tables]
    parts += [_html_figure(f) for f in s.figures]
    parts += [_html_block(b) for b in s.blocks]
    parts += [f"<p>{_t(p)}</p>" for p in s.notes]
    if s.command:
        parts.append(
            '<p class="small">Regenerate the inputs with:</p>'
            f"<pre><code>{_e(s.command)}</code></pre>"
        )
    parts.append("</section>")
    return "\n".join(p for p in parts if p)


def _provenance_table(report: Report) -> Table:
    return Table(
        ("input file", "written by wpsim", "git commit", "command"),
        report.reproducibility.provenance,
        key="provenance",
    )


def _repro_rows(report: Report) -> tuple[Table, Table, Table]:
    r = report.reproducibility
    versions = Table(
        ("package", "version"),
        (*((k, v) for k, v in r.versions.items()), *r.lock, ("git commit", r.git_commit)),
        key="versions",
    )
    seeds = Table(("what", "seed"), r.seeds, key="seeds")
    inputs = Table(
        ("input file", "kind", "contents", "bytes", "sha256"),
        tuple((i.path, i.kind, i.contents, str(i.size), i.sha256) for i in r.inputs),
        align="lllrl",
        key="inputs",
    )
    return versions, seeds, inputs


def to_html(report: Report) -> str:
    """The report as one self-contained HTML page (figures by relative path)."""
    versions, seeds, inputs = _repro_rows(report)
    r = report.reproducibility
    repro = "\n".join(
        [
            '<section id="reproducibility"><h2>Reproducibility</h2>',
            _html_table(versions),
            _html_table(seeds) if seeds.rows else "<p>No seeds recorded in the inputs.</p>",
            _html_table(inputs),
            _html_table(_provenance_table(report)) if r.provenance else "",
            *(
                f"<details><summary>Configuration of {_e(path)}</summary>"
                f"<pre><code>{_e(toml)}</code></pre></details>"
                for path, toml in r.configs
            ),
            '<p class="small">Rebuild this report from the same files with:</p>',
            f"<pre><code>{_e(r.command)}</code></pre>",
            "</section>",
        ]
    )
    toc = (
        "\n".join(f'<li><a href="#{_id(s.key)}">{_e(s.title)}</a></li>' for s in report.sections)
        + '\n<li><a href="#reproducibility">Reproducibility</a></li>'
    )
    return _PAGE.substitute(
        title=_e(report.title),
        css=_CSS,
        summary="\n".join(f"<p>{_t(p)}</p>" for p in report.summary),
        glance=_html_glance(report.glance),
        toc=toc,
        sections="\n".join(_html_section(s) for s in report.sections),
        repro=repro,
    )


# --------------------------------------------------------------------------- Markdown

_MD_SPECIAL = re.compile(r"([\\`*_\[\]<>|~$])")


def md_escape(text: object) -> str:
    """Plain text made literal in GitHub Markdown: punctuation that could start markup is
    backslash-escaped, ``&`` becomes ``&amp;`` and newlines become spaces (table-safe)."""
    s = str(text).replace("&", "&amp;")
    s = _MD_SPECIAL.sub(r"\\\1", s)
    return re.sub(r"\s*\n\s*", " ", s)


def _md_text(text: object) -> str:
    """Like :func:`md_escape`, but `backtick spans` stay code spans (their content is literal
    in Markdown already; a ``|`` inside is still escaped for tables)."""
    parts = re.split(r"(`[^`]+`)", re.sub(r"\s*\n\s*", " ", str(text)))
    out = []
    for i, part in enumerate(parts):
        if i % 2:
            out.append(part.replace("|", "\\|"))
        else:
            out.append(md_escape(part))
    return "".join(out)


def _md_table(t: Table) -> list[str]:
    align = t.align.ljust(len(t.header), "l")
    rule = "|" + "|".join("---:" if a == "r" else "---" for a in align) + "|"
    lines = [f"### {md_escape(t.title)}", ""] if t.title else []
    lines += ["| " + " | ".join(md_escape(h) for h in t.header) + " |", rule]
    lines += ["| " + " | ".join(md_escape(c) or " " for c in row) + " |" for row in t.rows]
    if t.caption:
        lines += ["", f"_{_md_text(t.caption)}_"]
    return lines


def _fence(code: str, lang: str = "sh") -> list[str]:
    """A fenced code block longer than any run of backticks inside ``code``."""
    longest = max((len(m) for m in re.findall(r"`+", code)), default=0)
    fence = "`" * max(3, longest + 1)
    return [f"{fence}{lang}", code.rstrip("\n"), fence]


def _md_missing(items: tuple[str, ...]) -> list[str]:
    if not items:
        return []
    return ["> **Missing:**", ">", *(f"> - {_md_text(m)}" for m in items), ""]


def _md_section(s: Section) -> list[str]:
    out = [f"## {md_escape(s.title)}", ""]
    out += _md_missing(s.missing)
    for p in s.paragraphs:
        out += [_md_text(p), ""]
    for t in s.tables:
        out += [*_md_table(t), ""]
    for f in s.figures:
        png = f"{FIGURE_DIR}/{f.stem}.png"
        svg = f"{FIGURE_DIR}/{f.stem}.svg"
        out += [f"![{md_escape(f.alt)}]({png})", "", f"{_md_text(f.caption)} ([SVG]({svg}))", ""]
    for b in s.blocks:
        out += [f"**{md_escape(b.title)}**", "", *_fence(b.text, "text"), ""]
    for p in s.notes:
        out += [_md_text(p), ""]
    if s.command:
        out += ["Regenerate the inputs with:", "", *_fence(s.command), ""]
    return out


def to_markdown(report: Report) -> str:
    """The report as GitHub-flavoured Markdown (images by relative path)."""
    versions, seeds, inputs = _repro_rows(report)
    out = [f"# {md_escape(report.title)}", ""]
    if report.glance:
        out += ["**At a glance:**", "", *(f"- {_md_text(m)}" for m in report.glance), ""]
    for p in report.summary:
        out += [_md_text(p), ""]
    out += ["Contents:", ""]
    out += [f"{i}. {md_escape(s.title)}" for i, s in enumerate(report.sections, 1)]
    out += [f"{len(report.sections) + 1}. Reproducibility", ""]
    for s in report.sections:
        out += _md_section(s)
    out += ["## Reproducibility", "", *_md_table(versions), ""]
    out += [*_md_table(seeds), ""] if seeds.rows else ["No seeds recorded in the inputs.", ""]
    out += [*_md_table(inputs), ""]
    if report.reproducibility.provenance:
        out += [*_md_table(_provenance_table(report)), ""]
    for path, toml in report.reproducibility.configs:
        out += [f"Configuration of {md_escape(path)}:", "", *_fence(toml, "toml"), ""]
    out += [
        "Rebuild this report from the same files with:",
        "",
        *_fence(report.reproducibility.command),
    ]
    return "\n".join(out) + "\n"
