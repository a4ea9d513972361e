"""Build the course as a static site: every notebook executed, with its plots, videos and printed numbers.

    python tools/build_site.py                  # full size, as the README's numbers were made (40 min or more)
    python tools/build_site.py --fast           # DP_LAB_FAST=1: every notebook shrunk to seconds
    python tools/build_site.py --out DIR        # somewhere else than build/site
    python tools/build_site.py --overwrite      # replace a site this tool built before
    python tools/build_site.py --only 01 04     # some notebooks only (the index lists those)
    python tools/build_site.py --executed DIR   # notebooks already executed (DIR/NN_name.ipynb), not run again
    python tools/build_site.py --dry-run        # check the notebooks, the docs and the output, build nothing

Open ``build/site/index.html`` in a browser; nothing runs there, and nothing is fetched from elsewhere.

What it writes, all inside the output folder::

    index.html            the notebooks, a line each, and the docs pages
    NN_name.html          each notebook of notebooks/ (01_..., in order), executed, with a nav bar and prev/next
    results.html, ...     each page of docs/ (markdown), with the same nav
    media/*.mp4, *.png    the videos and plots the pages show: files beside the pages, not base64 in them
    site.css, build.json  the style, and how the site was built (mode, commit, seconds per notebook)
    .dp_lab.json          the mark: a folder without it is never replaced, even with --overwrite

How: each notebook is executed with nbclient in a copy, in a scratch folder beside the output, so what a
notebook writes (demos, checkpoints, outputs/...) lands there and never in notebooks/. The scratch
folder goes when the build ends. nbconvert's HTMLExporter turns the executed copy into a page. Math is
rendered to MathML when the site is built (latex2mathml), so no page needs MathJax from a CDN. tqdm's
progress widgets become their final line of text, and a remote image (a badge) becomes its alt text.
The output goes through ``dp_lab.safety`` like every dp_lab output: checked before the work, written to
a temporary folder beside it and renamed into place at the end, never over a folder this tool did not make.
"""

from __future__ import annotations

import argparse
import base64
import datetime
import html
import json
import os
import posixpath
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KIND = "site"   # the dp_lab.safety kind of the output folder
NOTEBOOK_NAME = re.compile(r"^(\d\d)_.+\.ipynb$")
VIDEO_URI = re.compile(r"""(["'])data:video/(mp4|webm);base64,([A-Za-z0-9+/=\s]+)\1""")
WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
WIDGET_STATE = "application/vnd.jupyter.widget-state+json"

CSS = """\
body { margin: 0; }
.site-nav { position: sticky; top: 0; z-index: 10; display: flex; flex-wrap: wrap; gap: 0.2em 1em;
  padding: 0.6em 1.5em; background: #1f2937; font: 15px/1.4 system-ui, sans-serif; }
.site-nav a { color: #e5e7eb; text-decoration: none; }
.site-nav a.home { font-weight: 700; margin-right: 1em; }
.site-nav a.current { color: #fff; border-bottom: 2px solid #60a5fa; }
.site-banner { margin: 0; padding: 0.5em 1.5em; background: #fef3c7; color: #78350f;
  font: 14px/1.4 system-ui, sans-serif; }
.site-pager { display: flex; justify-content: space-between; gap: 1em; margin: 2em 0 0; padding: 1em 1.5em;
  border-top: 1px solid #d1d5db; font: 15px/1.4 system-ui, sans-serif; }
.site-page { max-width: 56em; margin: 0 auto; padding: 1em 1.5em 2em; font: 16px/1.55 system-ui, sans-serif;
  color: #111827; }
.site-page table { border-collapse: collapse; margin: 1em 0; }
.site-page th, .site-page td { border: 1px solid #d1d5db; padding: 0.3em 0.6em; vertical-align: top; }
.site-page pre { background: #f3f4f6; padding: 0.8em; overflow-x: auto; }
.site-page code { font-size: 0.92em; }
.site-page .muted { color: #6b7280; font-size: 0.92em; }
.site-page a.anchor-link { visibility: hidden; margin-left: 0.2em; text-decoration: none; }
.site-page :hover > a.anchor-link { visibility: visible; }
"""

# The notebook page: nbconvert's lab template without its CDN scripts (require.js, MathJax, mermaid,
# widgets), with the site's nav before the notebook and prev/next after it.
TEMPLATE = """\
{%- extends 'lab/index.html.j2' -%}
{%- block html_head_js -%}{%- endblock html_head_js -%}
{%- block jupyter_widgets -%}{%- endblock jupyter_widgets -%}
{%- block html_head_js_mathjax -%}{%- endblock html_head_js_mathjax -%}
{%- block html_head_js_mermaidjs -%}{%- endblock html_head_js_mermaidjs -%}
{%- block extra_css -%}<link rel="icon" href="data:,"><link rel="stylesheet" href="site.css">{%- endblock extra_css -%}
{%- block body_header -%}
<body class="jp-Notebook" data-jp-theme-light="true" data-jp-theme-name="JupyterLab Light">
{{ resources.site_header }}
<main>
{%- endblock body_header -%}
{%- block body_footer -%}
</main>
{{ resources.site_footer }}
</body>
{%- endblock body_footer -%}
"""

PAGE = """\
<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1.0">
<title>{title}</title>
<link rel="icon" href="data:,">
<link rel="stylesheet" href="site.css">
</head>
<body>
{header}
<main class="site-page">
{body}
</main>
{footer}
</body>
</html>
"""


class Page:
    """One page of the site: a notebook or a docs page."""

    def __init__(self, source: Path, title: str, summary: str = ""):
        self.source, self.title, self.summary = source, title, summary
        self.name = source.stem + ".html"
        self.is_notebook = source.suffix == ".ipynb"

    @property
    def short(self) -> str:
        """What the nav bar shows: the notebook's number, or the docs file's name (results.md: Results)."""
        return self.source.name[:2] if self.is_notebook else self.source.stem.replace("_", " ").capitalize()


# -- what goes in -----------------------------------------------------------------------------

def find_notebooks(only: list[str] | None) -> list[Path]:
    """notebooks/NN_*.ipynb in order (not notebooks/solutions/), or those whose number is in ``only``."""
    found = sorted(p for p in (ROOT / "notebooks").glob("*.ipynb") if NOTEBOOK_NAME.match(p.name))
    if only:
        missing = sorted(set(only) - {p.name[:2] for p in found})
        if missing:
            raise SystemExit(f"build_site: no notebook numbered {', '.join(missing)} in notebooks/ "
                             f"(there are {', '.join(p.name[:2] for p in found)})")
        found = [p for p in found if p.name[:2] in only]
    if not found:
        raise SystemExit("build_site: no notebooks/NN_*.ipynb found")
    return found


def readme_summaries() -> dict[str, str]:
    """{notebook file name: its "what you learn" line} from the README's notebooks table."""
    out = {}
    for line in (ROOT / "README.md").read_text().splitlines():
        m = re.search(r"`notebooks/(\d\d_[^`]+\.ipynb)`\s*\|\s*(.+?)\s*\|\s*$", line)
        if m:
            out[m.group(1)] = m.group(2)
    return out


def notebook_page(path: Path, summaries: dict[str, str]) -> Page:
    cells = json.loads(path.read_text())["cells"]
    first = "".join(cells[0]["source"]) if cells and cells[0]["cell_type"] == "markdown" else ""
    m = re.match(r"#\s+(.+)", first)
    title = m.group(1).strip() if m else path.stem
    return Page(path, title, summaries.get(path.name, ""))


def docs_page(path: Path) -> Page:
    m = re.search(r"^#\s+(.+)$", path.read_text(), re.M)
    return Page(path, m.group(1).strip() if m else path.stem.replace("_", " ").capitalize())


def find_docs() -> list[Path]:
    """docs/*.md, results.md first."""
    return sorted((ROOT / "docs").glob("*.md"), key=lambda p: (p.name != "results.md", p.name))


# -- markdown, with math as MathML and links that work in the site ----------------------------

def make_exporter(pages: list[Page]):
    """nbconvert's HTMLExporter with the site's template, images extracted to media/, and the site's markdown."""
    import jinja2
    from nbconvert import HTMLExporter
    from nbconvert.filters.markdown_mistune import IPythonRenderer, MarkdownWithMath
    from traitlets.config import Config

    from dp_lab.runtime import REPO_URL

    targets = {p.source.resolve(): p.name for p in pages}   # anything else links to GitHub

    class SiteRenderer(IPythonRenderer):
        """Math to MathML now (no MathJax in the page); repository links to site pages or to GitHub."""

        def __init__(self, base: Path, **kw):
            super().__init__(**kw)
            self.base = base

        def _math(self, body: str, display: str) -> str:
            import latex2mathml.converter

            try:
                return latex2mathml.converter.convert(body, display=display)
            except Exception:  # noqa: BLE001 - a formula latex2mathml can't read stays as its source
                return f"<code>{html.escape(body)}</code>"

        def inline_math(self, body: str) -> str:
            return self._math(body, "inline")

        def block_math(self, body: str) -> str:
            return self._math(body, "block")

        def latex_environment(self, name: str, body: str) -> str:
            return self._math(f"\\begin{{{name}}}{body}\\end{{{name}}}", "block")

        def link(self, text: str, url: str, title: str | None = None) -> str:
            return super().link(text, site_url(url, self.base, targets, REPO_URL), title)

        def image(self, text: str, url: str, title: str | None = None) -> str:
            if re.match(r"^https?://", url):   # offline the page could not show it: its alt text instead
                return f'<span class="remote-image">{html.escape(text)}</span>'
            return super().image(text, url, title)

    def markdown(source: str, base: Path, **kw) -> str:
        renderer = SiteRenderer(base, escape=False, anchor_link_text="¶", **kw)
        return MarkdownWithMath(renderer=renderer).render(source)

    class SiteExporter(HTMLExporter):
        @jinja2.pass_context
        def markdown2html(self, context, source):
            cell = context.get("cell", {})
            return markdown(source, ROOT / "notebooks", attachments=cell.get("attachments", {}))

    c = Config()
    c.ExtractOutputPreprocessor.enabled = True
    c.ExtractOutputPreprocessor.output_filename_template = "{unique_key}-{cell_index}-{index}{extension}"
    exporter = SiteExporter(config=c, extra_loaders=[jinja2.DictLoader({"site.html.j2": TEMPLATE})],
                            template_file="site.html.j2")
    return exporter, markdown


def site_url(url: str, base: Path, targets: dict[Path, str], repo_url: str) -> str:
    """A link as the site needs it: to another page of the site, or to the file on GitHub.

    ``base`` is the folder of the file the link is written in (notebooks/ or docs/)."""
    if not url or url.startswith("#") or re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", url) or url.startswith("//"):
        return url
    path, frag = (url.split("#", 1) + [""])[:2]
    target = (base / path).resolve()
    if target in targets:
        return targets[target] + (f"#{frag}" if frag else "")
    try:
        rel = target.relative_to(ROOT).as_posix()
    except ValueError:
        return url
    kind = "tree" if target.is_dir() else "blob"
    return f"{repo_url}/{kind}/main/{rel}" + (f"#{frag}" if frag else "")


# -- nav --------------------------------------------------------------------------------------

def header(pages: list[Page], current: Page | None, banner: str) -> str:
    links = [f'<a class="home{" current" if current is None else ""}" href="index.html">dp-lab</a>']
    for p in pages:
        cls = ' class="current"' if p is current else ""
        links.append(f'<a{cls} href="{p.name}" title="{html.escape(p.title)}">{html.escape(p.short)}</a>')
    nav = '<nav class="site-nav">' + "".join(links) + "</nav>"
    return nav + (f'\n<p class="site-banner">{banner}</p>' if banner else "")


def footer(pages: list[Page], current: Page | None) -> str:
    order = [None, *pages]
    i = order.index(current)
    prev = order[i - 1] if i > 0 else None
    nxt = order[i + 1] if i + 1 < len(order) else None

    def a(p: Page | None, rel: str, arrow: str) -> str:
        if i == 0 and rel == "prev":
            return "<span></span>"
        if p is None and rel == "prev":
            return f'<a rel="prev" href="index.html">{arrow} Contents</a>'
        if p is None:
            return "<span></span>"
        text = f"{arrow} {html.escape(p.title)}" if rel == "prev" else f"{html.escape(p.title)} {arrow}"
        return f'<a rel="{rel}" href="{p.name}">{text}</a>'

    return f'<nav class="site-pager">{a(prev, "prev", "←")}{a(nxt, "next", "→")}</nav>'


# -- notebooks --------------------------------------------------------------------------------

def executed_copy(path: Path, executed: Path, fast: bool):
    """The executed copy of notebook ``path`` in folder ``executed`` (what the test suite's notebook run left
    there), checked to be this notebook as it is now, run in the mode ``fast`` says: the same cells, each
    cell run, none failed."""
    import nbformat

    copy = executed / path.name
    if not copy.is_file():
        raise SystemExit(f"build_site: --executed {executed}: no {path.name} there")
    nb = nbformat.read(copy, as_version=4)
    now = nbformat.read(path, as_version=4)
    if [(c.cell_type, c.source) for c in nb.cells] != [(c.cell_type, c.source) for c in now.cells]:
        raise SystemExit(f"build_site: {copy} is not {path} as it is now (its cells differ): execute it again")
    code = [c for c in nb.cells if c.cell_type == "code" and c.source.strip()]
    if any(c.get("execution_count") is None for c in code) or \
            any(o.get("output_type") == "error" for c in code for o in c.get("outputs", [])):
        raise SystemExit(f"build_site: {copy} was not executed to the end without an error")
    if nb.metadata.get("dp_lab_fast") != fast:
        raise SystemExit(f"build_site: {copy} was executed {'at full size' if fast else 'in fast mode'} "
                         f"(or not by {execute.__name__}()); this build is {'fast' if fast else 'full size'}")
    return nb


def execute(path: Path, work: Path, fast: bool, timeout: int):
    """Execute a copy of ``path`` in ``work``/notebooks (its outputs/ go there), return the executed node."""
    import nbformat
    from nbclient import NotebookClient

    here = work / "notebooks"
    here.mkdir(parents=True, exist_ok=True)
    copy = here / path.name
    shutil.copyfile(path, copy)
    nb = nbformat.read(copy, as_version=4)
    old = os.environ.get("DP_LAB_FAST")
    os.environ["DP_LAB_FAST"] = "1" if fast else "0"
    try:
        NotebookClient(nb, timeout=timeout, kernel_name="python3",
                       resources={"metadata": {"path": str(here)}}).execute()
    finally:
        if old is None:
            os.environ.pop("DP_LAB_FAST", None)
        else:
            os.environ["DP_LAB_FAST"] = old
    nb.metadata["dp_lab_fast"] = fast   # the mode it ran in, which --executed checks
    nbformat.write(nb, copy)
    return nb


def widget_text(model_id: str, state: dict) -> str:
    """The text a widget last showed (tqdm's bar: its labels and a bar drawn in characters)."""
    model = state.get(model_id, {})
    s = model.get("state", {})
    name = model.get("model_name", "")
    if "children" in s:
        return "".join(widget_text(c.removeprefix("IPY_MODEL_"), state) for c in s["children"])
    if name in ("FloatProgressModel", "IntProgressModel"):
        lo, hi, v = s.get("min", 0), s.get("max", 100), s.get("value", 0)
        filled = round(10 * (v - lo) / (hi - lo)) if hi > lo else 10
        return "|" + "█" * filled + " " * (10 - filled) + "|"
    if "value" in s and isinstance(s["value"], str):
        return re.sub(r"[\u2007\xa0]", " ", html.unescape(re.sub(r"<[^>]+>", "", s["value"])))   # tqdm's figure spaces
    return ""


def flatten(nb, stem: str, media: Path) -> dict:
    """Videos out of the page into media/, widgets into text. Returns counts of what it found."""
    state = nb.metadata.pop("widgets", {}).get(WIDGET_STATE, {}).get("state", {})
    videos = widgets = 0
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            data = out.get("data", {})
            if WIDGET_VIEW in data:
                text = widget_text(data[WIDGET_VIEW].get("model_id", ""), state)
                out["data"] = {"text/plain": text or data.get("text/plain", "")}
                widgets += 1
            if "text/html" in data:
                def to_file(m):
                    nonlocal videos
                    videos += 1
                    name = f"{stem}-video-{videos}.{m.group(2)}"
                    (media / name).write_bytes(base64.b64decode(re.sub(r"\s", "", m.group(3))))
                    return f"{m.group(1)}media/{name}{m.group(1)}"
                text = "".join(data["text/html"]) if isinstance(data["text/html"], list) else data["text/html"]
                data["text/html"] = VIDEO_URI.sub(to_file, text)
    return {"videos": videos, "widgets": widgets}


def render_notebook(nb, page: Page, exporter, pages: list[Page], banner: str, site: Path) -> dict:
    resources = {"unique_key": page.source.stem, "output_files_dir": "media",
                 "metadata": {"name": page.title, "path": str(ROOT / "notebooks")},
                 "site_header": header(pages, page, banner), "site_footer": footer(pages, page)}
    nb.metadata["title"] = page.title
    body, resources = exporter.from_notebook_node(nb, resources=resources)
    for name, data in resources.get("outputs", {}).items():
        (site / name).write_bytes(data)
    (site / page.name).write_text(body)
    return {"images": len(resources.get("outputs", {}))}


# -- the index and the docs pages --------------------------------------------------------------

def render_docs(page: Page, markdown, pages: list[Page], banner: str, site: Path) -> None:
    body = markdown(page.source.read_text(), page.source.parent)
    (site / page.name).write_text(PAGE.format(title=html.escape(page.title), header=header(pages, page, banner),
                                              body=body, footer=footer(pages, page)))


def render_index(pages: list[Page], banner: str, record: dict, site: Path) -> None:
    rows = []
    for p in pages:
        if p.is_notebook:
            got = record["notebooks"][p.source.name]
            what = ", ".join(f"{got[k]} {k if got[k] != 1 else k[:-1]}" for k in ("images", "videos") if got[k])
            rows.append(f'<tr><td><a href="{p.name}">{html.escape(p.title)}</a></td><td>{html.escape(p.summary)}'
                        f'</td><td class="muted">{what or "text only"}</td></tr>')
    docs = "".join(f'<li><a href="{p.name}">{html.escape(p.title)}</a></li>' for p in pages if not p.is_notebook)
    mode = "fast mode (DP_LAB_FAST=1)" if record["fast"] else "full size"
    commit = f" from commit <code>{record['commit'][:10]}</code>" if record["commit"] else ""
    body = f"""<h1>dp-lab: Diffusion Policy on a laptop CPU</h1>
<p>A notebook course that teaches <strong>Diffusion Policy</strong> (Chi et al. 2023,
<a href="https://arxiv.org/abs/2303.04137">arXiv 2303.04137</a>) for robot manipulation in robosuite/MuJoCo,
on a laptop CPU. These pages are the notebooks as they ran, with their plots, videos and printed numbers:
read them here without running anything, or open one on Colab from the
<a href="{record['repo']}">repository</a>.</p>
<h2>The notebooks</h2>
<table><tr><th>notebook</th><th>what you learn</th><th>outputs</th></tr>
{"".join(rows)}
</table>
{f"<h2>More</h2><ul>{docs}</ul>" if docs else ""}
<p class="muted">Built {record['built'][:16].replace("T", " ")} UTC{commit}, {mode}, in {record['seconds'] / 60:.1f}
minutes, with <code>python tools/build_site.py{" --fast" if record["fast"] else ""}</code>.</p>"""
    (site / "index.html").write_text(PAGE.format(title="dp-lab", header=header(pages, None, banner), body=body,
                                                 footer=footer(pages, None)))


# -- the build ----------------------------------------------------------------------------------

def git_commit() -> str | None:
    try:
        r = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() or None


def build(site: Path, work: Path, notebooks: list[Path], fast: bool, timeout: int, say=print,
          executed: Path | None = None) -> dict:
    """Write the whole site into ``site`` (a fresh folder), executing the notebooks in ``work``, or taking
    their executed copies from ``executed``."""
    from dp_lab.runtime import REPO_URL

    start = time.monotonic()
    summaries = readme_summaries()
    pages = [notebook_page(p, summaries) for p in notebooks] + [docs_page(p) for p in find_docs()]
    banner = ("Built in fast mode (<code>DP_LAB_FAST=1</code>): training and evaluation are shrunk to seconds, so "
              "the numbers on these pages mean nothing. The full-size build is "
              "<code>python tools/build_site.py</code>.") if fast else ""
    media = site / "media"
    media.mkdir(parents=True)
    (site / "site.css").write_text(CSS)
    exporter, markdown = make_exporter(pages)
    record = {"fast": fast, "executed": str(executed) if executed else None,
              "built": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"), "commit": git_commit(), "repo": REPO_URL, "notebooks": {}}
    for page in pages:
        if not page.is_notebook:
            render_docs(page, markdown, pages, banner, site)
            continue
        t0 = time.monotonic()
        say(f"executing {page.source.name} ({'fast' if fast else 'full size'}) ..." if executed is None else
            f"taking {page.source.name} as executed in {executed}")
        from nbclient.exceptions import CellExecutionError
        try:
            nb = execute(page.source, work, fast, timeout) if executed is None else executed_copy(page.source, executed, fast)
        except CellExecutionError as exc:
            plain = re.sub(r"\x1b\[[0-9;]*m", "", str(exc))   # the traceback without its terminal colours
            raise SystemExit(f"build_site: {page.source.name} failed, so no site was written:\n{plain}") from None
        got = flatten(nb, page.source.stem, media)
        got.update(render_notebook(nb, page, exporter, pages, banner, site))
        got["seconds"] = round(time.monotonic() - t0, 1)
        record["notebooks"][page.source.name] = got
        say(f"  {page.name}: {got['images']} images, {got['videos']} videos, {got['seconds']:.0f} s")
    record["seconds"] = round(time.monotonic() - start, 1)
    render_index(pages, banner, record, site)
    (site / "build.json").write_text(json.dumps(record, indent=2) + "\n")
    return record


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python tools/build_site.py", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "build" / "site"), help="the site's folder (default build/site)")
    ap.add_argument("--fast", action="store_true",
                    help="execute with DP_LAB_FAST=1 (minutes; the numbers then mean nothing)")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace a site this tool built before (a folder without its mark is never replaced)")
    ap.add_argument("--only", nargs="+", metavar="NN", help="only these notebooks, by number (e.g. 01 04)")
    ap.add_argument("--timeout", type=int, default=3600, help="seconds one cell may run (default 3600)")
    ap.add_argument("--executed", metavar="DIR",
                    help="take each notebook already executed from DIR/NN_name.ipynb (it must hold the same cells, "
                         "run without an error, in the mode --fast says) instead of executing it again")
    ap.add_argument("--dry-run", action="store_true", help="check the notebooks, the docs and the output; build nothing")
    args = ap.parse_args(argv)
    if args.timeout <= 0:
        ap.error(f"--timeout must be > 0, got {args.timeout}")
    executed = Path(args.executed) if args.executed else None
    if executed is not None and not executed.is_dir():
        ap.error(f"--executed {executed}: no such folder")

    sys.path.insert(0, str(ROOT))
    from dp_lab import safety

    notebooks = find_notebooks(args.only)
    try:   # checked now, before an hour of work; again when the site is renamed into place
        out = safety.Output(args.out, KIND, overwrite=args.overwrite,
                            reads=[ROOT / "notebooks", ROOT / "docs", ROOT / "README.md", ROOT / "dp_lab"])
    except safety.OutputError as exc:
        print(f"build_site: {exc}", file=sys.stderr)
        return 2
    if executed is not None:   # refused now, before the docs pages are built
        for p in notebooks:
            executed_copy(p, executed, args.fast)
    if args.dry_run:
        print(f"dry run: would write {out.shown} from {len(notebooks)} notebooks "
              f"({'taken from ' + str(executed) if executed else 'executed ' + ('fast' if args.fast else 'at full size')})"
              f" and {len(find_docs())} docs pages")
        return 0
    t0 = time.monotonic()
    with out.write() as tmp:
        record = build(tmp, tmp.parent / "work", notebooks, args.fast, args.timeout, executed=executed)
        shutil.rmtree(tmp.parent / "work", ignore_errors=True)   # absent when every notebook came --executed
    n = len(record["notebooks"])
    print(f"wrote {out.shown}: {n} notebook{'s' * (n != 1)}, {len(list((out.path / 'media').iterdir()))} media "
          f"files, in {(time.monotonic() - t0) / 60:.1f} min; open {posixpath.join(str(out.shown), 'index.html')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
