"""Every committed Markdown table under results/ renders: each row has its header's columns.

A GitHub-flavoured Markdown table row is split into cells at every ``|`` that is not escaped
(``\\|``), also inside code spans; a row with more or fewer cells than the header breaks the
table. The report writer escapes cell content (``md_cell``) and cuts long notes at a word.
"""

import re
import subprocess
from pathlib import Path

import pytest

from runner.study.markdown import md_cell

ROOT = Path(__file__).resolve().parents[3]


def committed_markdown() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files", "results"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout.split()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        out = [str(p.relative_to(ROOT)) for p in (ROOT / "results").rglob("*.md")]
    return [ROOT / p for p in out if p.endswith(".md")]


def cells(line: str) -> list[str]:
    body = line.strip()
    body = body[1:] if body.startswith("|") else body
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    return re.split(r"(?<!\\)\|", body)


DELIMITER = re.compile(r"\|?(\s*:?-+:?\s*\|)+\s*(:?-+:?\s*)?")


def tables(text: str) -> list[list[str]]:
    """Tables: runs of lines starting with ``|`` whose second line is a delimiter row.

    (Without a delimiter row GFM renders the lines as a paragraph, not as a table.)
    """
    found, block, fenced = [], [], False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
        if not fenced and line.lstrip().startswith("|"):
            block.append(line)
        elif block:
            found.append(block)
            block = []
    if block:
        found.append(block)
    return [b for b in found if len(b) >= 2 and DELIMITER.fullmatch(b[1].strip())]


def test_there_are_committed_tables():
    assert any(tables(p.read_text()) for p in committed_markdown())


@pytest.mark.parametrize("path", committed_markdown(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_row_has_the_header_s_columns(path):
    for block in tables(path.read_text()):
        header = cells(block[0])
        assert len(cells(block[1])) == len(header), (path, block[1])
        for row in block[2:]:
            assert len(cells(row)) == len(header), f"{path.name}: {row}"


def test_md_cell_escapes_pipes_joins_lines_and_cuts_at_a_word():
    assert md_cell("|q| > 6.28 rad\nor more") == "\\|q\\| > 6.28 rad or more"
    long = "instance 'plant': fmi2DoStep returned Error at t = 0.004 s " + "word " * 40
    out = md_cell(long, limit=80)
    assert out.endswith(" …") and len(out) <= 82
    assert long.startswith(out[:-2]) and long[len(out) - 2] == " "  # cut before a space

