"""The scripts' and reports' tables (:mod:`envmatte.evaluate.tables`): Markdown, headings, fixed-width rows."""

import pytest

from envmatte.evaluate.tables import cell, fixed_row, heading, markdown, markdown_row


def test_tables():
    rows = [["sphere", 0.012345, None, 0.5], ["goblet-on-pan", float("nan"), 3, 0.25]]
    assert markdown(rows, ["scene", "mse", "images", "low_confidence"], [None, ".4f", None, ".0%"]) == (
        "| scene | MSE | images | low confidence |\n"
        "|---|---|---|---|\n"
        "| sphere | 0.0123 | | 50% |\n"
        "| goblet-on-pan | nan | 3 | 25% |")
    assert heading("transport_w1_px") == "transport W1 px" and heading("K rows") == "K rows"
    assert markdown_row(["a", 1.5], [None, lambda v: f"{v:g} s"]) == "| a | 1.5 s |"
    assert cell("text", ".3f") == "text" and cell(2, ".3f") == "2.000"
    # fixed width: right-aligned, left-aligned (negative) and unpadded cells, one space apart
    assert fixed_row([2, "qian", 0.5, "1.0x"], [3, -6, 7, None], [None, None, ".2f", None]) == "  2 qian      0.50 1.0x"
    assert fixed_row(["k", "method"], [3, -6]) == "  k method"
    with pytest.raises(ValueError, match="2 values but 1 widths"):
        fixed_row([1, 2], [3])
