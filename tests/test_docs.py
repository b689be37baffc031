"""The README and docs/ link to files and sections that exist (a moved paragraph must not leave a dead link)."""

import re
from pathlib import Path

from conftest import REPO

LINK = re.compile(r"\]\(([^)\s]+)\)")
HEADING = re.compile(r"^#+ (.*)$", re.MULTILINE)
FENCE = re.compile(r"^```.*?^```", re.MULTILINE | re.DOTALL)  # a code block's "# comment" is not a heading


def github_anchor(heading):
    """The fragment GitHub gives a heading: lower case, punctuation dropped, spaces as hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def dead_links(page):
    """Each relative link of a markdown page whose file, or whose #section in a markdown file, is missing."""
    dead = []
    for link in LINK.findall(page.read_text()):
        if link.startswith(("http://", "https://", "mailto:")):
            continue
        path, _, fragment = link.partition("#")
        target = page.parent / path if path else page
        if not target.exists():
            dead.append(f"{page.name}: {link} (no such file)")
        elif fragment and target.suffix == ".md":
            if fragment not in {github_anchor(h) for h in HEADING.findall(FENCE.sub("", target.read_text()))}:
                dead.append(f"{page.name}: {link} (no such section)")
    return dead


def test_the_front_door_and_the_docs_have_no_dead_links():
    pages = [REPO / "README.md", REPO / "data" / "agents" / "README.md", *sorted((REPO / "docs").glob("*.md"))]
    assert len(pages) > 10
    dead = [line for page in pages for line in dead_links(page)]
    assert not dead, "\n".join(dead)


def test_a_missing_file_or_section_is_a_dead_link(tmp_path: Path):
    (tmp_path / "other.md").write_text("# The `tuned` block, again\n\n```bash\n# the tuned block\n```\n")
    page = tmp_path / "page.md"
    page.write_text(
        "[ok](other.md#the-tuned-block-again) [ok](#top) [web](https://example.org/x#y)\n"
        "[gone](missing.md) [wrong](other.md#the-tuned-block)\n\n# Top\n"
    )
    assert dead_links(page) == [
        "page.md: missing.md (no such file)",
        "page.md: other.md#the-tuned-block (no such section)",
    ]
