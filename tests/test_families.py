"""The backdrop families of the acquisition contract: the validator's, the document's, the drawn ones."""

from pathlib import Path

import numpy as np
import pytest

from envmatte.acquisition import plan
from envmatte.acquisition.manifest import FAMILIES, _check_entry
from envmatte.errors import AcquisitionError

#: One entry per backdrop family, with the keys its manifest rule needs.
SAMPLES = {"black": {}, "solid": {"value": 0.5}, "stripes": {"axis": "row", "level": 2},
           "frequency": {"axis": "col", "k": 2, "phase_setting": 0, "phases_deg": [0.0, 90.0], "t": 3, "N": 40},
           "blocks": {"blocks": 4, "seed": 1, "t": 2}, "sweep": {"angle": 45, "position": 7.0, "width": 2.0},
           "haar": {"level": 1, "row": 0, "col": 1, "kind": "d"}, "ramp": {}, "checkerboard": {"size": 4},
           "natural": {"seed": 0, "t": 1}}


def test_every_family_is_documented_checked_and_shown():
    # docs/acquisition-format.md's table of families is the contract for other writers: each family the
    # validator accepts has a row there, each row is one it accepts, and each accepted entry can be shown
    # (a family accepted on open that no backdrop draws, as "image" was until issue 29, fails at extraction)
    doc = (Path(__file__).parents[1] / "docs" / "acquisition-format.md").read_text().splitlines()
    start = doc.index("| family | keys | backdrop |")
    table = doc[start + 2:]
    table = table[:next((i for i, line in enumerate(table) if not line.startswith("|")), len(table))]
    rows = [line.split("|")[1].strip().strip("`") for line in table]
    assert set(rows) == FAMILIES == set(SAMPLES), (rows, FAMILIES)
    n = 16
    for fam, keys in SAMPLES.items():
        entry = {"family": fam, **keys}
        _check_entry(entry, fam)
        img = plan.image(entry, n)
        assert img.shape[:2] == (n, n) and np.all((img >= 0) & (img <= 1)), fam
    with pytest.raises(AcquisitionError, match="unknown family 'image'"):
        _check_entry({"family": "image"}, "frame 0")
