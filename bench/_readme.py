"""The README's generated tables: the part between ``<!-- bench:NAME -->`` markers, and the usual
ending of a bench script (print the table, optionally write it to a file and into the README)."""

from __future__ import annotations

from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def replace_section(text: str, name: str, body: str) -> str:
    """``text`` with the part between ``<!-- bench:NAME -->`` and ``<!-- /bench:NAME -->`` replaced."""
    begin, end = f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"
    if begin not in text or end not in text:
        raise SystemExit(f"README.md has no {begin} … {end} section")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{begin}\n{body.rstrip()}\n{end}{tail}"


def publish(text: str, section: str, *, markdown: Path | None = None, readme: bool = False) -> None:
    """Print ``text``; write it to ``markdown`` if given, and into the README's ``section`` if
    ``readme``."""
    print(text)
    if markdown is not None:
        markdown.write_text(text)
    if readme:
        README.write_text(replace_section(README.read_text(), section, text))
        print(f"rewrote the {section} table of {README}")
