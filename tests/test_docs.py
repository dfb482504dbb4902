"""Documentation that has to stay in step with the tree: the index of docs/decisions/ lists every
note, every docs/ link in it resolves, and the README stays a front door (issue 33): short, the
two-command quick start near the top, at most ten known limits each linking to its measurement,
and every relative link of the user pages resolving."""
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def test_decision_index_lists_every_note():
    index = (DOCS / "decisions" / "README.md").read_text(encoding="utf-8")
    linked = set(re.findall(r"\]\(([\w.-]+\.md)\)", index))
    notes = {p.name for p in (DOCS / "decisions").glob("*.md")} - {"README.md"}
    assert notes - linked == set(), f"not in docs/decisions/README.md: {sorted(notes - linked)}"
    assert linked - notes == set(), f"listed but missing: {sorted(linked - notes)}"


def test_architecture_links_resolve():
    text = (DOCS / "architecture.md").read_text(encoding="utf-8")
    for target in re.findall(r"\]\(([^)#]+)\)", text):
        assert (DOCS / target).exists(), f"docs/architecture.md links to a missing {target}"


def _relative_links(path: Path) -> list[str]:
    """The relative link targets of a Markdown file, without #fragments (web links left out)."""
    targets = re.findall(r"\]\(([^)\s]+)\)", path.read_text(encoding="utf-8"))
    return [t.split("#")[0] for t in targets if not re.match(r"[a-z]+:", t) and not t.startswith("#")]


def test_readme_is_a_front_door():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 150, f"README.md has {len(lines)} lines (at most 150; the rest goes to docs/)"
    top = "\n".join(lines[:30])
    assert "make demo" in top and "make test" in top       # .ci/run runs `make test`
    start = lines.index("## Known limits")
    end = next(i for i in range(start + 1, len(lines)) if lines[i].startswith("## "))
    limits = [l for l in lines[start:end] if l.startswith("- ")]
    assert 1 <= len(limits) <= 10
    assert all(re.search(r"\]\([^)]+\)", l) for l in limits), "each known limit links to where it is measured"


def test_user_pages_links_resolve():
    for page in (ROOT / "README.md", DOCS / "usage.md", DOCS / "status.md", DOCS / "development.md"):
        for target in _relative_links(page):
            if target:
                assert (page.parent / target).exists(), f"{page.relative_to(ROOT)} links to a missing {target}"


def test_the_tracked_tree_stays_under_5_mb():
    """The device machine gets the working tree plus the carried wheels (taichi alone is 54 MiB) in
    64 MiB: the tracked files must stay under 5 MB (the brief). Published figures are the usual
    cause; a superseded evaluation's figures leave the tree (git keeps them)."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    files = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z"], capture_output=True, check=True).stdout
    paths = [ROOT / p for p in files.decode().split("\0") if p]
    total = sum(p.stat().st_size for p in paths if p.is_file())
    biggest = sorted(paths, key=lambda p: p.stat().st_size if p.is_file() else 0)[-3:]
    assert total < 5_000_000, f"tracked tree {total / 1e6:.2f} MB; largest: {[str(p.relative_to(ROOT)) for p in biggest]}"
