"""The documentation's shape: README.md is a front door (small, every relative link
resolves), and every page under docs/ is reachable from mkdocs.yml's nav.

``mkdocs build --strict`` (``make docs``, run by ``make test``) checks the links between the
pages and their anchors; these tests say plainly what is wrong when a page is added without
a nav entry, a nav entry names no page, or the README grows back into a wall.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
DOCS = REPO / "docs"
MKDOCS_YML = REPO / "mkdocs.yml"
README_MAX_BYTES = 12 * 1024

# [text](target) and ![alt](target), and reference definitions "[name]: target"
_INLINE_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_REF_LINK = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+.*)?$", re.MULTILINE)
_FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
_CODE_SPAN = re.compile(r"`[^`\n]*`")


class _TolerantLoader(yaml.SafeLoader):
    """mkdocs.yml names Python objects (``!!python/name:...``) for its extensions: read them
    as plain text, without importing anything."""


_TolerantLoader.add_multi_constructor(
    "tag:yaml.org,2002:python/", lambda loader, suffix, node: f"!!python/{suffix}")


def _links(markdown: str) -> list[str]:
    """The link targets of a Markdown text, outside code blocks and code spans."""
    prose = _CODE_SPAN.sub("", _FENCE.sub("", markdown))
    return _INLINE_LINK.findall(prose) + _REF_LINK.findall(prose)


def _relative(target: str) -> str | None:
    """The file part of a relative link; None for a URL, a mail address or a bare anchor."""
    parts = urlsplit(target)
    if parts.scheme or parts.netloc or not parts.path:
        return None
    return unquote(parts.path)


def _nav_pages(nav: object) -> list[str]:
    """Every page path in a mkdocs nav (nested sections, titled or bare entries)."""
    if isinstance(nav, str):
        return [] if _relative(nav) is None else [nav]
    if isinstance(nav, list):
        return [p for item in nav for p in _nav_pages(item)]
    if isinstance(nav, dict):
        return [p for value in nav.values() for p in _nav_pages(value)]
    return []


def _mkdocs_config() -> dict:
    return yaml.load(MKDOCS_YML.read_text(encoding="utf-8"), Loader=_TolerantLoader)


def _doc_pages() -> set[str]:
    """The Markdown pages mkdocs builds: every .md under docs/ but the excluded folders."""
    excluded = [line.strip().strip("/") for line in
                str(_mkdocs_config().get("exclude_docs") or "").splitlines() if line.strip()]
    pages = set()
    for path in DOCS.rglob("*.md"):
        rel = path.relative_to(DOCS).as_posix()
        if not any(rel == e or rel.startswith(e + "/") for e in excluded):
            pages.add(rel)
    return pages


def test_readme_is_a_front_door_of_at_most_12_kb():
    size = README.stat().st_size
    assert size <= README_MAX_BYTES, (
        f"README.md is {size} bytes, over {README_MAX_BYTES}: move the detail to a page "
        "under docs/ and link it")


def test_every_relative_link_in_the_readme_resolves():
    targets = [t for t in _links(README.read_text(encoding="utf-8")) if _relative(t)]
    assert targets, "README.md links nothing relative: the docs should be reachable from it"
    missing = [t for t in targets if not (REPO / _relative(t)).exists()]
    assert not missing, f"README.md links files that do not exist: {missing}"


def test_the_readme_links_every_top_level_page_of_the_manual():
    linked = {Path(_relative(t)).as_posix() for t in _links(README.read_text(encoding="utf-8"))
              if _relative(t)}
    top = {f"docs/{p}" for p in _nav_pages(_mkdocs_config()["nav"]) if "/" not in p}
    assert not top - linked, f"README.md does not link these pages: {sorted(top - linked)}"


def test_every_page_under_docs_is_in_the_nav_and_every_nav_entry_exists():
    nav = _nav_pages(_mkdocs_config()["nav"])
    assert len(nav) == len(set(nav)), f"pages listed twice in the nav: {nav}"
    pages = _doc_pages()
    assert not pages - set(nav), f"pages missing from mkdocs.yml's nav: {sorted(pages - set(nav))}"
    assert not set(nav) - pages, f"nav entries with no page: {sorted(set(nav) - pages)}"


def test_every_relative_link_between_the_pages_names_a_file():
    broken = []
    for page in sorted(_doc_pages()):
        path = DOCS / page
        for target in _links(path.read_text(encoding="utf-8")):
            rel = _relative(target)
            if rel is None:
                continue
            resolved = (path.parent / rel).resolve()
            if not resolved.is_relative_to(DOCS.resolve()):
                broken.append(f"{page}: {target} (outside docs/: the site cannot serve it)")
            elif not resolved.exists():
                broken.append(f"{page}: {target}")
    assert not broken, "broken links:\n" + "\n".join(broken)


def test_the_link_reader_sees_links_and_ignores_code():
    # the helpers above must find what they are meant to find, or the tests could not fail
    text = ("See [the guide](docs/rest-api.md#errors) and ![shot](docs/img/a.png).\n"
            "[ref]: docs/cli.md\n"
            "`[not](a-link.md)`\n```sh\n[neither](b.md)\n```\n[web](https://example.org/x.md)\n")
    assert _links(text) == ["docs/rest-api.md#errors", "docs/img/a.png",
                            "https://example.org/x.md", "docs/cli.md"]
    assert [_relative(t) for t in _links(text)] == ["docs/rest-api.md", "docs/img/a.png",
                                                   None, "docs/cli.md"]
    assert _nav_pages([{"A": "a.md"}, {"B": [{"C": "b/c.md"}, "d.md"]}, {"W": "https://x.org"}]
                      ) == ["a.md", "b/c.md", "d.md"]


def test_the_run_page_screenshot_is_a_png():
    png = DOCS / "img" / "run-page.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f"{png} is not a PNG"


def test_the_site_builds_in_strict_mode(tmp_path):
    mkdocs = shutil.which("mkdocs", path=str(Path(sys.executable).parent))
    if mkdocs is None:
        pytest.skip("mkdocs is not installed in this environment (the test extra has it)")
    # not --quiet: it hides the warnings, and strict mode then has none to count
    r = subprocess.run([mkdocs, "build", "--strict", "--site-dir", str(tmp_path)],
                       cwd=REPO, capture_output=True, text=True, timeout=300,
                       env={"NO_MKDOCS_2_WARNING": "1", "PATH": str(Path(sys.executable).parent)})
    assert r.returncode == 0, r.stdout + r.stderr
    assert (tmp_path / "index.html").is_file()
