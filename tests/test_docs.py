"""Documentation that has to stay in step with the tree: the index of docs/decisions/ lists every
note, and every docs/ link in it resolves."""
import re
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs"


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
