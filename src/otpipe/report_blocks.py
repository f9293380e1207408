"""Copies of a report's tables in another markdown file (the README), kept equal to the report.

A copy is a block between two markers naming the report's section by its heading:

    <!-- report: Table 1, locomotion, 1 expert demo -->
    ...
    <!-- /report -->

`synced` replaces each block's body with that section's tables as the report has them now:
from the section's first table line up to its `Source:` line (the published numbers' source,
which a copy leaves out) or its end, so a table's ratio line comes with it. Text
outside the blocks is left as it is. `otpipe grid-report --readme README.md` rewrites them
with the report; a test checks the committed README against the committed report.
"""

from __future__ import annotations

import re
from pathlib import Path

from otpipe.io import write_text_atomic

_BLOCK = re.compile(r"^<!-- report: (?P<title>[^\n]+?) -->\n(?P<body>.*?)^<!-- /report -->$", re.M | re.S)
_OPENING = re.compile(r"^<!-- report: ", re.M)
_SECTION = re.compile(r"^#{2,4} (?P<title>[^\n]+)\n(?P<body>.*?)(?=^#{2,4} |\Z)", re.M | re.S)


def report_tables(report_md: str) -> dict[str, str]:
    """Each section's heading and its tables (with what lies between and after them, up to
    its `Source:` line), for the sections that have a table."""
    tables = {}
    for section in _SECTION.finditer(report_md):
        lines = section["body"].splitlines()
        first = next((i for i, line in enumerate(lines) if line.startswith("|")), None)
        if first is None:
            continue
        end = next((i for i, line in enumerate(lines) if i > first and line.startswith("Source:")), len(lines))
        tables[section["title"].strip()] = "\n".join(lines[first:end]).strip("\n") + "\n"
    return tables


def synced(text: str, report_md: str, where: str = "the file") -> str:
    """`text` with every block's body replaced by its section's tables in `report_md`; a block
    naming no section of the report, or one left open, is a ValueError naming `where`."""
    tables = report_tables(report_md)
    blocks = list(_BLOCK.finditer(text))
    if len(blocks) != len(_OPENING.findall(text)):
        raise ValueError(f"{where}: a '<!-- report: ... -->' block without its '<!-- /report -->'")
    unknown = [b["title"] for b in blocks if b["title"] not in tables]
    if unknown:
        raise ValueError(f"{where}: the report has no table under {unknown[0]!r} (its tables: {sorted(tables)})")
    return _BLOCK.sub(lambda b: f"<!-- report: {b['title']} -->\n{tables[b['title']]}<!-- /report -->", text)


def sync_file(path: str | Path, report_md: str) -> int:
    """Rewrite `path`'s blocks from `report_md` (in place, atomically); the number of blocks."""
    path = Path(path)
    text = path.read_text()
    new = synced(text, report_md, str(path))
    if new != text:
        write_text_atomic(path, new)
    return len(_BLOCK.findall(text))
