"""The markdown table writer: the exact form of the tables in results/, and its error."""

import pytest

from casadi_hri.tables import pipe_table


def test_pipe_table_writes_the_results_form():
    assert pipe_table(["a", "b [m]"], [[1, "x"], [0.5, ""]]) == ["| a | b [m] |", "|---|---|", "| 1 | x |", "| 0.5 | |"]
    assert pipe_table(["", "c"], []) == ["| | c |", "|---|---|"]


def test_pipe_table_rejects_a_ragged_row():
    with pytest.raises(ValueError, match="a table row has 1 cells; expected 2"):
        pipe_table(["a", "b"], [["only"]])
