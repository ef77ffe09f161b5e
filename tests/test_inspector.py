"""The pixel inspector's sparse marginals (evaluate/inspector.py), against a per-row reference."""

import numpy as np

from envmatte.evaluate import inspector as ins


def _reference(v: np.ndarray) -> list:
    """One row as the inspector's definition says: entries >= KEEP of the largest, the MOST largest of them,
    in texel order, weights as ``float(f"{w:.3g}")`` (the per-row loop the vectorised version replaced)."""
    top = v.max() if v.size else 0.0
    if top <= 0:
        return []
    idx = np.flatnonzero(v >= ins.KEEP * top)
    idx = idx[np.argsort(-v[idx], kind="stable")[:ins.MOST]]
    return [[int(i), float(f"{v[i]:.3g}")] for i in np.sort(idx)]


def test_sparse_marginals_match_the_per_row_definition():
    rng = np.random.default_rng(3)
    n = 256
    rows = [np.zeros(n),                                   # no weight: nothing to show
            np.eye(n)[17],                                 # one texel
            np.r_[np.full(10, 1e-3), np.full(n - 10, 0.0)] + np.eye(n)[200],  # small entries under KEEP go
            rng.permutation(np.linspace(1, 2, n)),         # crowded, distinct: the MOST largest
            rng.random(n) ** 6 * 10.0 ** -rng.uniform(0, 6, n)]  # every decade of weights
    v = np.stack(rows)
    got = ins._sparse(v)
    assert got == [_reference(r) for r in v]
    assert got[0] == [] and got[1] == [[17, 1.0]] and got[2] == [[200, 1.0]]
    assert len(got[3]) == ins.MOST and [t for t, _ in got[3]] == sorted(t for t, _ in got[3])


def test_three_significant_digits_are_the_text_round_trip():
    rng = np.random.default_rng(4)
    x = np.concatenate([rng.random(20000), 10.0 ** -rng.uniform(0, 12, 20000), [0.0, 1.0, 0.9995, 0.00999]])
    np.testing.assert_array_equal(ins._three_digits(x), [float(f"{v:.3g}") for v in x])
