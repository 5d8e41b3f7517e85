"""Every relative link in README.md and docs/*.md resolves to a file in the repository (and every
in-page anchor to a heading), so the documentation a clone ships cannot point at nothing."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def anchors(markdown: str) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to hyphens."""
    out = set()
    for line in markdown.splitlines():
        m = re.match(r"#+\s+(.*)", line)
        if m:
            out.add(re.sub(r"[^\w\- ]", "", m.group(1).strip().lower()).replace(" ", "-"))
    return out


def relative_links(path: Path) -> list[str]:
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)  # code blocks hold no links
    return [t for t in LINK.findall(text) if not re.match(r"[a-z]+:", t)]


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(doc):
    broken = []
    for target in relative_links(doc):
        file, _, anchor = target.partition("#")
        dest = (doc.parent / file).resolve() if file else doc
        if not dest.exists() or ROOT not in dest.parents and dest != ROOT:
            broken.append(target)
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest.read_text()):
            broken.append(target)
    assert not broken, f"{doc.relative_to(ROOT)} links to nothing: {broken}"


def test_readme_links_the_design_and_every_doc():
    links = {t.partition("#")[0] for t in relative_links(ROOT / "README.md")}
    expected = {
        "docs/design.md",
        "docs/perception.md",
        "docs/risk.md",
        "docs/calibration.md",
        "docs/benchmarks.md",
        "docs/rerun.md",
    }
    assert expected <= links, f"README.md does not link {sorted(expected - links)}"
    assert "DESIGN.md" not in (ROOT / "README.md").read_text(), "README.md still sends readers to an outside DESIGN.md"


def test_the_checker_sees_a_broken_link(tmp_path):
    doc = tmp_path / "x.md"
    doc.write_text("# Title\n[ok](#title) [gone](nowhere.md) ![img](pic.png)\n```\n[in code](ignored.md)\n```\n")
    assert relative_links(doc) == ["#title", "nowhere.md", "pic.png"]
    assert anchors(doc.read_text()) == {"title"}
