"""The course as a static site: ``tools/build_site.py`` builds it, and a real browser reads it.

One build for the whole module (full tier), of two notebooks: 01 (plots, math, a progress bar) and 04
(plots and videos), from the runs of those notebooks that the notebook tests made (``--executed``), so
each notebook executes once a test run; in fast mode under ``DP_LAB_FAST=1``, as CI runs it. The
refusals need no build and are in the quick tier. Then Debian's chromium, driven by playwright (which downloads no browser here),
opens every page from a local HTTP server, starting at the index and following every link: no console
error, every image shown, every video playable from its own .mp4 file, every link to a page that
loads, and nothing fetched from another host. Without a chromium on the machine the browser tests skip
(``.ci/run`` installs Debian's); the build tests run anyway.
"""

from __future__ import annotations

import functools
import hashlib
import html
import json
import os
import re
import subprocess
import sys
import threading
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import urldefrag, urlparse

import pytest

from dp_lab.runtime import is_fast

ROOT = Path(__file__).resolve().parents[1]
BUILD = [sys.executable, str(ROOT / "tools" / "build_site.py")]
ONLY = ("01", "04")
PAGES = {"01": "01_multimodal_toy.html", "04": "04_evaluate_stack.html"}


def notebook_hashes() -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted((ROOT / "notebooks").glob("*.ipynb"))}


@pytest.fixture(scope="module")
def site(tmp_path_factory, executed_notebook):
    out = tmp_path_factory.mktemp("site") / "site"
    before = notebook_hashes()
    executed = {executed_notebook(ROOT / "notebooks" / PAGES[n].replace(".html", ".ipynb")).parent for n in ONLY}
    assert len(executed) == 1
    r = subprocess.run([*BUILD, *(["--fast"] if is_fast() else []), "--only", *ONLY, "--executed", str(*executed),
                        "--out", str(out)], capture_output=True, text=True, timeout=1800, cwd=ROOT)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-5000:]
    assert f"wrote {out}" in r.stdout and "taking 01_multimodal_toy.ipynb as executed in" in r.stdout
    assert notebook_hashes() == before, "building the site changed a notebook in notebooks/"
    return out


# -- the build, read as files ----------------------------------------------------------------------

@pytest.mark.full
@pytest.mark.xdist_group("notebooks")
def test_the_site_has_a_page_per_notebook_and_docs_page_and_its_media(site):
    docs = sorted(p.stem for p in (ROOT / "docs").glob("*.md"))
    assert "results" in docs
    for name in ["index.html", "site.css", *PAGES.values(), *(f"{d}.html" for d in docs)]:
        assert (site / name).is_file(), name
    mark = json.loads((site / ".dp_lab.json").read_text())
    assert mark["dp_lab_kind"] == "site" and "index.html" in mark["entries"]
    record = json.loads((site / "build.json").read_text())
    assert record["fast"] is is_fast() and record["executed"]
    assert list(record["notebooks"]) == ["01_multimodal_toy.ipynb", "04_evaluate_stack.ipynb"]
    assert record["notebooks"]["04_evaluate_stack.ipynb"]["videos"] >= 1
    assert all(n["images"] >= 1 for n in record["notebooks"].values())
    assert record["notebooks"]["01_multimodal_toy.ipynb"]["widgets"] >= 1   # tqdm's bar, as text


@pytest.mark.full
@pytest.mark.xdist_group("notebooks")
def test_videos_and_plots_are_files_beside_the_pages_not_blobs_inside_them(site):
    from dp_lab.sim.video import read_mp4

    videos = sorted((site / "media").glob("*.mp4"))
    assert videos and all(v.name.startswith("04_evaluate_stack-") for v in videos)
    for v in videos:
        frames = read_mp4(v)
        assert frames.ndim == 4 and len(frames) > 1 and frames.std() > 0, v   # a real, moving video
    assert list((site / "media").glob("01_multimodal_toy-*.png"))
    for page in site.glob("*.html"):
        text = page.read_text()
        assert "data:video" not in text, page.name
        assert not [src for src in re.findall(r'<img[^>]*\ssrc="([^"]*)"', text) if src.startswith("data:")], page.name
        assert "<script src=" not in text, f"{page.name} loads a script from elsewhere"
    page04 = (site / PAGES["04"]).read_text()
    for v in videos:
        assert f'src="media/{v.name}"' in page04


@pytest.mark.full
@pytest.mark.xdist_group("notebooks")
def test_pages_show_printed_numbers_math_and_a_fast_mode_warning(site):
    page01 = (site / PAGES["01"]).read_text()
    assert f"fast mode: {is_fast()}" in page01                           # a printed output
    assert "<math" in page01 and "\\sqrt" not in page01.split("<math", 1)[1][:20000]   # math as MathML
    assert "toy diffusion" in page01 and "██" in page01                  # tqdm's widget, as its last line
    index = (site / "index.html").read_text()
    assert ("Built in fast mode" in index and "the numbers on these pages mean nothing" in page01) is is_fast()
    readme = (ROOT / "README.md").read_text()
    line = next(row for row in readme.splitlines() if "`notebooks/01_multimodal_toy.ipynb`" in row)
    summary = line.rstrip(" |").rsplit("|", 1)[1].strip()
    assert summary.replace("'", "&#x27;") in index or summary in index   # the README's one line, on the index


@pytest.mark.full
@pytest.mark.xdist_group("notebooks")
def test_the_results_page_keeps_the_readmes_results_and_commands(site):
    page = (site / "results.html").read_text()
    text = html.unescape(re.sub(r"<[^>]+>", "", page))
    assert "<table>" in page and "lift_lowdim" in text and "49/50 = 98%" in text
    assert "python -m dp_lab eval --checkpoint data/checkpoints/stack_lowdim.pt --episodes 50" in text
    assert 'href="colab.html"' in page   # a link between docs pages points at the site's page


# -- refusals: checked before any notebook runs ---------------------------------------------------

def run_build(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*BUILD, "--fast", *args], capture_output=True, text=True, timeout=120, cwd=ROOT)


def test_it_refuses_a_folder_it_did_not_make_even_with_overwrite(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    for extra in ((), ("--overwrite",)):
        r = run_build("--out", str(mine), *extra)
        assert r.returncode == 2 and "executing" not in r.stdout, r.stdout + r.stderr
        assert r.stderr.count("\n") == 1 and str(mine) in r.stderr
    assert "already exists; pass --overwrite" in run_build("--out", str(mine)).stderr
    assert "has no dp_lab mark" in run_build("--out", str(mine), "--overwrite").stderr
    assert sorted(os.listdir(mine)) == ["notes.txt"] and (mine / "notes.txt").read_text() == "keep me"


@pytest.mark.full
def test_a_stale_or_unfinished_executed_copy_and_a_dry_run(tmp_path):
    import nbformat

    nb = nbformat.read(ROOT / "notebooks" / "01_multimodal_toy.ipynb", as_version=4)
    (tmp_path / "01_multimodal_toy.ipynb").write_text(nbformat.writes(nb))   # never executed
    r = run_build("--only", "01", "--executed", str(tmp_path), "--out", str(tmp_path / "site"))
    assert r.returncode != 0 and "was not executed to the end without an error" in r.stderr, r.stderr
    nb.cells[-1].source += "\n# edited since"
    (tmp_path / "01_multimodal_toy.ipynb").write_text(nbformat.writes(nb))
    r = run_build("--only", "01", "--executed", str(tmp_path), "--out", str(tmp_path / "site"))
    assert r.returncode != 0 and "its cells differ" in r.stderr, r.stderr
    r = run_build("--only", "01", "04", "--dry-run", "--out", str(tmp_path / "site"))
    assert r.returncode == 0 and "dry run: would write" in r.stdout and "from 2 notebooks" in r.stdout, r.stderr
    assert not (tmp_path / "site").exists()


@pytest.mark.full
@pytest.mark.xdist_group("notebooks")
def test_it_refuses_its_own_site_without_overwrite_and_the_notebooks_folder_always(site):
    listing = sorted(p.name for p in site.rglob("*"))
    r = run_build("--out", str(site))
    assert r.returncode == 2 and "already exists; pass --overwrite" in r.stderr
    assert sorted(p.name for p in site.rglob("*")) == listing
    r = run_build("--out", str(ROOT / "notebooks"), "--overwrite")
    assert r.returncode == 2 and "input" in r.stderr
    r = run_build("--only", "99", "--out", str(site))
    assert r.returncode != 0 and "no notebook numbered 99" in r.stderr


# -- the site, read by a browser ---------------------------------------------------------------------

class QuietHandler(SimpleHTTPRequestHandler):
    def log_message(self, format, *args):   # noqa: A002 - the base class's name
        pass


@pytest.fixture(scope="module")
def served(site):
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(QuietHandler, directory=str(site)))
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}/"
    httpd.shutdown()
    httpd.server_close()


VIDEO_STATE = """v => ({src: v.currentSrc, ready: v.readyState, duration: v.duration,
                        error: v.error && v.error.code, time: v.currentTime})"""


@pytest.fixture(scope="module")
def crawl(browser, served):
    return read_site(browser, served)


def read_site(browser, served: str, say=lambda msg: None) -> dict:
    """Every page reachable from the index: {"pages": {url: what the browser saw there}, "elsewhere": [urls
    of other hosts that a page asked for], "root": served}."""
    host = urlparse(served).netloc
    seen, todo = {}, [served + "index.html"]
    context = browser.new_context()
    elsewhere = []

    def route(r):
        if urlparse(r.request.url).netloc == host or r.request.url.startswith("data:"):
            r.continue_()
        else:
            elsewhere.append(r.request.url)
            r.abort()

    context.route("**/*", route)
    context.set_default_timeout(60_000)
    while todo:
        url = todo.pop(0)
        if url in seen:
            continue
        say(f"opening {url}")
        page = context.new_page()
        errors = []
        page.on("console", lambda m, errors=errors: m.type == "error" and errors.append(m.text))
        page.on("pageerror", lambda e, errors=errors: errors.append(str(e)))
        page.on("requestfailed", lambda q, errors=errors: errors.append(f"{q.url}: {q.failure}"))
        page.on("response", lambda r, errors=errors: r.status >= 400 and errors.append(f"{r.url}: {r.status}"))
        response = page.goto(url, wait_until="load", timeout=120_000)
        info = {"status": response.status if response else None, "errors": errors,
                "title": page.title(), "nav": page.eval_on_selector_all(".site-nav a", "as => as.map(a => a.href)"),
                "next": page.eval_on_selector_all(".site-pager a[rel=next]", "as => as.map(a => a.href)"),
                "images": page.eval_on_selector_all(
                    "img", "is => is.map(i => ({src: i.currentSrc, complete: i.complete, width: i.naturalWidth}))"),
                "math": page.eval_on_selector_all("math", "ms => ms.length"),
                "videos": []}
        for video in page.query_selector_all("video"):
            video.scroll_into_view_if_needed()
            # not awaited: with a <source> that fails, play()'s promise never settles
            video.evaluate("v => { v.muted = true; v.play().catch(() => null); }")
            try:
                page.wait_for_function("v => v.readyState >= 2 && v.duration > 0 && v.currentTime > 0", arg=video,
                                       timeout=30_000)
            except Exception:   # noqa: BLE001 - the state below says what was missing
                pass
            info["videos"].append(video.evaluate(VIDEO_STATE))
        links = page.eval_on_selector_all("a[href]", "as => as.map(a => a.href)")
        info["links"] = [urldefrag(u)[0] for u in links if urlparse(u).netloc == host]
        seen[url] = info
        todo += [u for u in info["links"] if u not in seen]
        page.close()
    context.close()
    return {"pages": seen, "elsewhere": elsewhere, "root": served}


@pytest.mark.full
@pytest.mark.xdist_group("notebooks")
def test_every_page_loads_without_console_errors(crawl, site):
    pages = crawl["pages"]
    assert {u.rsplit("/", 1)[1] for u in pages} == {p.name for p in site.glob("*.html")}, \
        "every page of the site is reachable from the index, and only those"
    for url, info in pages.items():
        assert info["status"] == 200, url
        assert info["errors"] == [], f"{url}: {info['errors']}"
    assert crawl["elsewhere"] == [], "the site fetched from another host; it must read offline"


@pytest.mark.full
@pytest.mark.xdist_group("notebooks")
def test_every_image_appears(crawl):
    for name in PAGES.values():
        assert crawl["pages"][crawl["root"] + name]["images"], f"{name} shows no image"
    for url, info in crawl["pages"].items():
        for img in info["images"]:
            assert img["complete"] and img["width"] > 0, f"{url}: {img['src']} did not appear"


@pytest.mark.full
@pytest.mark.xdist_group("notebooks")
def test_the_videos_play_from_their_mp4_files(crawl):
    videos = crawl["pages"][crawl["root"] + PAGES["04"]]["videos"]
    assert videos, "notebook 04's page shows no video"
    for v in videos:
        assert v["src"].startswith(crawl["root"] + "media/") and v["src"].endswith(".mp4"), v
        assert v["error"] is None and v["ready"] >= 1 and v["duration"] > 0, v
        assert v["time"] > 0, f"{v['src']} loaded but did not play: {v}"


@pytest.mark.full
@pytest.mark.xdist_group("notebooks")
def test_the_links_between_pages_work_and_every_page_has_the_same_nav(crawl):
    pages = crawl["pages"]
    for url, info in pages.items():
        for link in info["links"]:
            assert link in pages and pages[link]["status"] == 200, f"{url} links to {link}, which does not load"
    navs = {tuple(info["nav"]) for info in pages.values()}
    assert len(navs) == 1, "every page shows the same nav bar"
    nav = navs.pop()
    assert nav[0].endswith("/index.html") and set(nav) == set(pages)
    # prev/next walk the pages in the nav's order, from the index to the last page
    url, walked = nav[0], [nav[0]]
    while pages[url]["next"]:
        url = pages[url]["next"][0]
        walked.append(url)
    assert walked == list(nav)
    assert pages[crawl["root"] + PAGES["01"]]["math"] > 0   # math as MathML, drawn by the browser itself
