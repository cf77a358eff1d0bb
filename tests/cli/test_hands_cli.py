"""`crosshand hands list | show | suggest` on the real assets."""
from __future__ import annotations

from crosshand.cli import main


def test_hands_list_one_line_per_hand(capsys):
    assert main(["hands", "list"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    rows = {l.split()[0]: l.split() for l in lines[1:]}
    expected = {"ability": "6", "allegro": "16", "xhand": "12", "leap": "16", "shadow": "24", "shadow_no_forearm": "24"}
    for uid, dof in expected.items():
        assert rows[uid][1] == dof and rows[uid][2].isdigit()
    assert "procedural/<seed>" in rows


def test_hands_show_writes_a_png(tmp_path, capsys):
    out = tmp_path / "ability.png"
    assert main(["hands", "show", "ability", "--out", str(out), "--dpi", "40"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 5000


def test_hands_show_unknown_uid_is_a_clean_error(tmp_path, capsys):
    assert main(["hands", "show", "nope", "--out", str(tmp_path / "x.png")]) == 1
    err = capsys.readouterr().err
    assert "unknown hand 'nope'" in err and "ability" in err
