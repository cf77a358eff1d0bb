"""bench/reproduce.py: its sections of docs/results.md are replaced in place (the rest of the file
kept), and at toy scale (synthetic pushing data, seconds per trial) it drives both sweeps to
finished tables."""
from __future__ import annotations


import pytest

from crosshand.core.paths import REPO_ROOT
from support.bench_script import load_bench_script


def test_sections_are_replaced_in_place_and_other_text_is_kept(tmp_path):
    rp = load_bench_script("reproduce")
    f = tmp_path / "results.md"
    f.write_text("# Results\n\nhand-written intro\n\n<!-- reproduce:fig2 -->\nold fig2\n<!-- /reproduce:fig2 -->\n\ntail text\n")
    rp.write_sections(f, {"fig2": "## Fig. 2\nnew fig2", "fig4": "## Fig. 4\nfirst fig4"})
    text = f.read_text()
    assert "old fig2" not in text and "new fig2" in text and "first fig4" in text
    assert "hand-written intro" in text and "tail text" in text
    assert text.index("new fig2") < text.index("tail text") < text.index("first fig4")  # replaced where it was
    rp.write_sections(f, {"fig4": "## Fig. 4\nsecond fig4"})
    text = f.read_text()
    assert text.count("<!-- reproduce:fig4 -->") == 1 and "second fig4" in text and "first fig4" not in text


def test_table1_needs_the_cotraining_sweep(tmp_path):
    rp = load_bench_script("reproduce")
    with pytest.raises(SystemExit, match="run fig4 first"):
        rp.main(["--scale", "small", "--only", "table1", "--out", str(tmp_path), "--dry-run"])


@pytest.mark.slow
def test_toy_scale_drives_both_sweeps_to_tables(tmp_path, monkeypatch):
    monkeypatch.chdir(REPO_ROOT)
    rp = load_bench_script("reproduce")
    results = tmp_path / "results.md"
    assert rp.main(["--scale", "toy", "--out", str(tmp_path / "work"), "--only", "fig2", "fig4",
                    "--results", str(results)]) == 0
    text = results.read_text()
    for name in ("fig2", "fig4"):
        assert f"<!-- reproduce:{name} -->" in text and f"<!-- /reproduce:{name} -->" in text
    assert "| task | target |" in text or "| task |" in text          # the sweep's own table is inline
    assert "synthetic toy data" in text                               # and it says what the toy scale is
    assert len(list((tmp_path / "work" / "fig4" / "results").glob("*.json"))) == 3   # ratios 0, 1 and sim-only
