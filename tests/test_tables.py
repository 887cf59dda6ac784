"""The markdown table writer: the exact form of the tables in results/, and its error."""

import pytest

from casadi_hri.tables import MISSING, footnotes, markdown_text, pipe_table


def test_pipe_table_writes_the_results_form():
    assert pipe_table(["a", "b [m]"], [[1, "x"], [0.5, ""]]) == ["| a | b [m] |", "|---|---|", "| 1 | x |", "| 0.5 | |"]
    assert pipe_table(["", "c"], []) == ["| | c |", "|---|---|"]


def test_pipe_table_rejects_a_ragged_row():
    with pytest.raises(ValueError, match="a table row has 1 cells; expected 2"):
        pipe_table(["a", "b"], [["only"]])


def test_footnotes_explain_missing_cells_as_paragraphs_escaped_for_html():
    """One paragraph per reason, below a blank line (a line right under a table is one of its rows); markup and
    HTML characters of the names are escaped, so that a page rendered to HTML shows them as written."""
    lines = footnotes({"no successful run to average over": ["task time in A", "task time in <b>B_1|*</b> & C"]})
    assert lines == [
        "",
        f"{MISSING} task time in A; task time in &lt;b&gt;B\\_1\\|\\*&lt;/b&gt; &amp; C: no successful run to "
        "average over.",
    ]
    assert footnotes({}) == []
    assert markdown_text("a\\b `c`") == "a\\\\b \\`c\\`"
