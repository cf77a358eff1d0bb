"""Marked sections of a shared text file (a results or benchmarks page written by several tools).

Each tool owns the text between its own begin and end marker lines and rewrites only that; the rest
of the file (other tools' sections, hand-written text) is kept byte for byte. The block is

    <begin>
    <body>
    <end>

A file without the markers gets the block appended on a new line; a missing file is created (from
`new_file`, then the block). The blank lines that followed an old end marker are dropped, so
rewriting a section never grows the file. The write is atomic (crosshand.core.atomic): a reader sees
the old file or the new one, never half of one.

    from crosshand.core.sections import write_section
    write_section("docs/results.md", "<!-- mytool: begin -->", "<!-- mytool: end -->", "## My table\n...")
"""
from __future__ import annotations

import os
from pathlib import Path

from crosshand.core.errors import ConfigError


def block(begin: str, end: str, body: str) -> str:
    """The marked block: the markers on their own lines, the body between, one newline after end."""
    body = body if not body or body.endswith("\n") else body + "\n"
    return f"{begin}\n{body}{end}\n"


def replace_section(text: str, begin: str, end: str, body: str, where: str = "the text") -> str:
    """`text` with the section between `begin` and `end` replaced by `body` (appended when the text
    has neither marker). A text with one marker and not the other, or the end before the begin, is
    a damaged file: raised (ConfigError), since guessing the section's extent could eat other text."""
    if not begin or not end or begin == end or "\n" in begin or "\n" in end:
        raise ConfigError(f"section markers must be two different non-empty single lines, got {begin!r} / {end!r}")
    new = block(begin, end, body)
    i, j = text.find(begin), text.find(end)
    if i < 0 and j < 0:
        return text + ("\n" if text and not text.endswith("\n") else "") + new
    if i < 0 or j < 0 or j < i:
        found = "only the begin marker" if j < 0 else ("only the end marker" if i < 0 else "the end marker first")
        raise ConfigError(f"{where}: {found} of the section {begin!r} ... {end!r}: fix the file by hand "
                          f"(nothing was written)")
    return text[:i] + new + text[j + len(end):].lstrip("\n")


def write_section(path: str | os.PathLike, begin: str, end: str, body: str, new_file: str = "") -> None:
    """Rewrite the marked section of the file at `path` (module doc), atomically; a missing file
    (and its folder) is created with `new_file` before the block."""
    from crosshand.core.atomic import write_bytes_atomic

    path = Path(path)
    old = path.read_text() if path.is_file() else new_file
    text = replace_section(old, begin, end, body, where=str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(path, text.encode())
