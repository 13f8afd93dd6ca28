"""Every relative link in README.md and docs/*.md leads to a file of the checkout, and every #anchor to a heading
of its target (GitHub's anchors: the heading lower-cased, punctuation dropped, spaces made hyphens)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

# A document linked before it is written; an entry here excuses only its absence, and fails once the file exists.
PENDING: set[Path] = set()

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^\s*(```|~~~)")


def prose_lines(text: str) -> list[str]:
    """The lines outside fenced code blocks, where a link or a heading means one."""
    lines, fenced = [], False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
        elif not fenced:
            lines.append(line)
    return lines


def anchors(document: Path) -> set[str]:
    found: set[str] = set()
    for line in prose_lines(document.read_text(encoding="utf-8")):
        heading = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if heading:
            slug = re.sub(r"[^\w\- ]", "", heading.group(1).lower()).replace(" ", "-")
            unique, count = slug, 1
            while unique in found:  # GitHub numbers a repeated heading's anchor
                unique, count = f"{slug}-{count}", count + 1
            found.add(unique)
    return found


def relative_links(document: Path) -> list[str]:
    targets = [m.group(1) for line in prose_lines(document.read_text(encoding="utf-8")) for m in LINK.finditer(line)]
    return [t for t in targets if not re.match(r"^[a-z][a-z0-9+.-]*:", t)]  # http:, https:, mailto: …


def test_the_link_checker_sees_links_and_anchors(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("# A title: `code`, 2023.02a\n\n[x](other.md#part) ![y](img.png) [z](https://e.org)\n"
                    "```\n[not](a-link.md)\n```\n## A title: `code`, 2023.02a\n", encoding="utf-8")
    assert relative_links(page) == ["other.md#part", "img.png"]
    assert anchors(page) == {"a-title-code-202302a", "a-title-code-202302a-1"}


@pytest.mark.parametrize("document", DOCUMENTS, ids=[str(d.relative_to(ROOT)) for d in DOCUMENTS])
def test_every_relative_link_resolves(document):
    broken = []
    for link in relative_links(document):
        path, _, anchor = link.partition("#")
        target = (document.parent / path).resolve() if path else document
        if target in PENDING and not target.exists():
            continue
        if not target.exists():
            broken.append(f"{link}: no file {target.relative_to(ROOT) if target.is_relative_to(ROOT) else target}")
        elif not target.is_relative_to(ROOT):
            broken.append(f"{link}: outside the checkout")
        elif anchor and target.suffix == ".md" and anchor not in anchors(target):
            broken.append(f"{link}: no heading with the anchor #{anchor} in {target.relative_to(ROOT)}")
    assert broken == []


def test_pending_documents_are_still_missing():
    # Once a pending document is merged, its links are checked like any other: remove it from PENDING.
    assert [p.name for p in PENDING if p.exists()] == []


def test_the_readme_is_a_quickstart_that_needs_nothing_outside_the_checkout():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(readme.splitlines()) <= 130
    assert "../shared" not in readme and (ROOT / "docs" / "index.md").exists()
