"""crosshand.core.sections: one tool's marked block of a shared file is rewritten, the rest kept."""
from __future__ import annotations

import pytest

from crosshand.core.errors import ConfigError
from crosshand.core.sections import replace_section, write_section

B, E = "<!-- t: begin -->", "<!-- t: end -->"


def test_a_missing_file_is_created_with_its_header_then_the_block(tmp_path):
    f = tmp_path / "sub" / "r.md"
    write_section(f, B, E, "body v1", new_file="# Results\n")
    assert f.read_text() == f"# Results\n{B}\nbody v1\n{E}\n"   # the body got its newline
    assert [p.name for p in f.parent.iterdir()] == ["r.md"]    # no temporary file left


def test_the_section_is_replaced_in_place_and_every_other_byte_kept(tmp_path):
    f = tmp_path / "r.md"
    head, tail = "# R\n\nintro\n<!-- other: begin -->\nx\n<!-- other: end -->\n\n", "## Later\nkept\n"
    f.write_text(head + f"{B}\nold\nlines\n{E}\n\n\n" + tail)
    write_section(f, B, E, "new\n")
    assert f.read_text() == head + f"{B}\nnew\n{E}\n" + tail   # blank lines after the old end dropped
    write_section(f, B, E, "new\n")
    assert f.read_text() == head + f"{B}\nnew\n{E}\n" + tail   # rewriting never grows the file


def test_a_file_without_the_markers_gets_the_block_appended_on_a_new_line():
    assert replace_section("no markers", B, E, "x") == f"no markers\n{B}\nx\n{E}\n"
    assert replace_section("ends\n", B, E, "x") == f"ends\n{B}\nx\n{E}\n"
    two = replace_section(replace_section("", B, E, "a"), "<!-- u -->", "<!-- /u -->", "b")
    assert two == f"{B}\na\n{E}\n<!-- u -->\nb\n<!-- /u -->\n"   # a second tool's section beside the first


@pytest.mark.parametrize("damaged", [f"x\n{B}\nhalf", f"x\n{E}\nhalf", f"{E}\n{B}\n"])
def test_a_damaged_section_is_a_one_line_error_and_the_file_is_untouched(tmp_path, damaged):
    f = tmp_path / "r.md"
    f.write_text(damaged)
    with pytest.raises(ConfigError, match="fix the file by hand"):
        write_section(f, B, E, "new")
    assert f.read_text() == damaged


def test_markers_must_be_two_different_lines():
    for b, e in [("", E), (B, B), ("a\nb", E)]:
        with pytest.raises(ConfigError, match="markers"):
            replace_section("", b, e, "x")
