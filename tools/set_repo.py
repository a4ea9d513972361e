"""Move the course to another repository address: rewrites the one constant and everything that copies it.

    python tools/set_repo.py https://github.com/<owner>/<name>

It changes ``REPO_URL`` in ``dp_lab/runtime.py``, the ``REPO = "..."`` line of every notebook's install
cell, and every Open-in-Colab badge (README and notebooks). ``tests/test_colab.py`` checks that they
all agree with ``dp_lab.REPO_URL``.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONSTANT = re.compile(r'^REPO_URL = "([^"]+)"$', re.M)
CELL = re.compile(r'^REPO = "([^"]+)"', re.M)
BADGE = re.compile(r"colab\.research\.google\.com/github/([^/\s)]+/[^/\s)]+)/blob/")


def current() -> str:
    return CONSTANT.search((ROOT / "dp_lab" / "runtime.py").read_text()).group(1)


def github_path(url: str) -> str:
    """'owner/name' of a GitHub address (what Colab's badge links need)."""
    m = re.fullmatch(r"https://github\.com/([^/]+/[^/]+?)(\.git)?/?", url)
    if not m:
        raise SystemExit(f"set_repo: {url!r} is not a https://github.com/<owner>/<name> address")
    return m.group(1)


def rewrite(text: str, url: str) -> str:
    """``text`` (runtime.py, the README, a cell's source) with every copy of the address set to ``url``."""
    text = CONSTANT.sub(f'REPO_URL = "{url}"', text)
    text = CELL.sub(f'REPO = "{url}"', text)
    if url.startswith("https://github.com/"):
        text = BADGE.sub(f"colab.research.google.com/github/{github_path(url)}/blob/", text)
    return text


def rewrite_notebook(text: str, url: str) -> str:
    """A notebook's JSON with each cell's source rewritten (the file keeps its layout)."""
    nb = json.loads(text)
    for cell in nb["cells"]:
        cell["source"] = rewrite("".join(cell["source"]), url).splitlines(keepends=True)
    return json.dumps(nb, indent=1, ensure_ascii=False) + "\n"


def files() -> list[Path]:
    return [ROOT / "dp_lab" / "runtime.py", ROOT / "README.md", *sorted((ROOT / "notebooks").glob("*.ipynb"))]


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__)
        return 2
    url = argv[0].rstrip("/")
    github_path(url)
    for path in files():
        old = path.read_text()
        new = rewrite_notebook(old, url) if path.suffix == ".ipynb" else rewrite(old, url)
        if new != old:
            path.write_text(new)
            print(f"rewrote {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
