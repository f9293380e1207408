"""The README's copies of the grid report's tables are the report's own."""

from pathlib import Path

import pytest

from otpipe.report_blocks import report_tables, sync_file, synced

ROOT = Path(__file__).resolve().parents[1]

REPORT = """# Grid

Runs:

- run 1

#### Table A

Intro that is not copied.

| a | b |
|---|---|
| 1 | 2 |

ratio line

Source: a paper.

#### Notes

No table here.

#### Table B

| c |
|---|
| 3 |
"""


def test_each_section_with_a_table_gives_its_tables_up_to_the_source_line():
    assert report_tables(REPORT) == {
        "Table A": "| a | b |\n|---|---|\n| 1 | 2 |\n\nratio line\n",
        "Table B": "| c |\n|---|\n| 3 |\n",
    }


def test_blocks_take_their_sections_tables_and_the_text_around_them_stays():
    text = (
        "Top.\n<!-- report: Table B -->\nold\n<!-- /report -->\n"
        "Middle.\n<!-- report: Table A -->\n<!-- /report -->\nEnd.\n"
    )
    new = synced(text, REPORT)
    assert new == (
        "Top.\n<!-- report: Table B -->\n| c |\n|---|\n| 3 |\n<!-- /report -->\nMiddle.\n"
        "<!-- report: Table A -->\n| a | b |\n|---|---|\n| 1 | 2 |\n\nratio line\n<!-- /report -->\nEnd.\n"
    )
    assert synced(new, REPORT) == new


@pytest.mark.parametrize(
    "text, message",
    [
        ("<!-- report: Notes -->\n<!-- /report -->\n", "README.md: the report has no table under 'Notes'"),
        ("<!-- report: Table A -->\n| a |\n", "README.md: a '<!-- report: ... -->' block without its"),
    ],
)
def test_a_block_naming_no_table_or_left_open_is_refused_and_the_file_kept(tmp_path, text, message):
    readme = tmp_path / "README.md"
    readme.write_text(text)
    with pytest.raises(ValueError, match=message):
        sync_file(readme, REPORT)
    assert readme.read_text() == text


def test_the_committed_readme_copies_the_committed_grid_report():
    readme = (ROOT / "README.md").read_text()
    report = (ROOT / "docs" / "results" / "report-grid-cpu" / "report.md").read_text()
    assert readme.count("<!-- report: ") >= 6
    assert synced(readme, report, "README.md") == readme, (
        "README.md's tables differ from the report's: run otpipe grid-report ... --readme README.md"
    )
