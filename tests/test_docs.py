"""README.md and docs/: every relative link resolves (file and anchor), the README stays a
short front page, and prose lines stay readable in a terminal."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
README_MAX_LINES = 150
LINE_MAX = 100

_FENCE = re.compile(r"^```.*?^```", re.M | re.S)
_INLINE_CODE = re.compile(r"`[^`\n]*`")
_LINK = re.compile(r"!?\[[^\]]*\]\(([^()\s]+)\)")


def prose(text: str) -> str:
    """``text`` without fenced code blocks and inline code spans."""
    return _INLINE_CODE.sub("", _FENCE.sub("", text))


def anchors(page: Path) -> set[str]:
    """GitHub's heading anchors of ``page``: lowercased, punctuation dropped, spaces to
    hyphens, a repeated one numbered."""
    seen: dict[str, int] = {}
    out = set()
    for heading in re.findall(r"^#+ +(.+?) *$", _FENCE.sub("", page.read_text()), re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        out.add(slug if count == 0 else f"{slug}-{count}")
    return out


def relative_links(page: Path) -> list[str]:
    links = _LINK.findall(prose(page.read_text()))
    return [link for link in links if not re.match(r"[a-z][a-z0-9+.-]*:", link)]


def test_the_pages_are_found() -> None:
    names = {p.relative_to(ROOT).as_posix() for p in PAGES}
    assert {"README.md", "docs/paper-map.md", "docs/results.md"} <= names, names
    assert any(name.startswith("docs/decisions/") for name in names)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_resolves(page: Path) -> None:
    for link in relative_links(page):
        path, _, anchor = link.partition("#")
        target = (page.parent / path).resolve() if path else page
        assert target.exists(), f"{page.name}: {link} -> {target} does not exist"
        if anchor:
            assert target.suffix == ".md", f"{page.name}: {link}: an anchor on a non-page"
            assert anchor in anchors(target), f"{page.name}: {link}: no such heading"


def test_the_readme_links_every_page() -> None:
    linked = {(ROOT / link.partition("#")[0]).resolve() for link in relative_links(PAGES[0])}
    pages = {*(ROOT / "docs").glob("*.md"), ROOT / "docs" / "decisions" / "README.md"}
    assert pages <= linked, sorted(p.name for p in pages - linked)


def test_every_page_the_code_names_exists() -> None:
    """The code keeps a one-line reason and a link (``# why: ... (docs/decisions/<page>.md)``)."""
    named: dict[str, set[str]] = {}
    for folder in ("server", "db", "web_viewer", "bench", "cmpdb", "tests", "docker"):
        for source in (ROOT / folder).rglob("*"):
            if source.suffix in (".py", ".yaml", ".xml") and source.is_file():
                for path in re.findall(r"\bdocs/[\w/.-]*\w\.md\b", source.read_text()):
                    named.setdefault(path, set()).add(source.relative_to(ROOT).as_posix())
    assert any(path.startswith("docs/decisions/") for path in named), named
    missing = {path: sorted(where) for path, where in named.items() if not (ROOT / path).is_file()}
    assert not missing, missing


def test_the_readme_is_short() -> None:
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, len(lines)
    assert max(map(len, lines)) <= LINE_MAX, max(lines, key=len)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_prose_lines_fit_a_terminal(page: Path) -> None:
    """Table rows and code blocks may be longer (neither can wrap)."""
    long = [
        line
        for line in _FENCE.sub("", page.read_text()).splitlines()
        if len(line) > LINE_MAX and not line.startswith("|")
    ]
    assert not long, long
