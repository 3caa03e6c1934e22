"""experiments/identification_study.py rewrites only its own part of docs/identification_study.md."""

from pathlib import Path
from experiment_loader import load_experiment

ROOT = Path(__file__).resolve().parents[1]


def _script():
    return load_experiment("identification_study")


def test_the_page_keeps_what_the_script_did_not_write():
    m = _script()
    page = (ROOT / "docs" / "identification_study.md").read_text()
    assert page.count(m.BEGIN) == 1 and page.count(m.END) == 1
    ours, theirs = page.split(m.END, 1)
    assert "## Mismatch study" in theirs and "## Mismatch study" not in ours
    new = m.within_markers(page, "# regenerated\n")
    assert new.split(m.END, 1)[1] == theirs  # everything after the block, byte for byte
    assert "# regenerated" in new and "## Results" not in new.split(m.END, 1)[0]
    assert m.within_markers(new, "# again\n").count("## Mismatch study") == 1
    # a page that was never the script's keeps its old text after the new block
    assert m.within_markers("notes\n", "t\n") == f"{m.BEGIN}\nt\n{m.END}\n\nnotes\n"
