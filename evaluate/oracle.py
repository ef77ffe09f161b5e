"""The separable oracle: the true transport's own row and column marginals through Eq. (4).

It shows the error of the row-times-column model itself (Section 6's
limitation), apart from any error of frequency recovery: a method cannot beat
it except by luck of noise.
"""

from __future__ import annotations

import numpy as np

from envmatte.extract import weights
from envmatte.extract.matte import EnvironmentMatte
from envmatte.simulate.acquisition import Acquisition, open_acquisition
from envmatte.simulate.compose import marginal_operators


def oracle_matte(acquisition, threshold: float = 0.0, mask=None, max_lines: int = 1 << 30) -> EnvironmentMatte:
    """Matte from the ground truth: ``W_row``, ``W_col`` = normalised marginals of ``T``.

    Parameters
    ----------
    threshold : float
        ``T`` applied to the marginals (0 keeps them whole; 0.5 is the paper's).
    mask : ndarray of bool, optional
        Default: the true object mask.
    """
    acq = acquisition if isinstance(acquisition, Acquisition) else open_acquisition(acquisition)
    truth = acq.truth
    if truth is None:
        msg = f"{acq.path} has no ground truth: the oracle needs a simulated acquisition"
        raise ValueError(msg)
    h, w, c = acq.shape
    n = int(acq.manifest["n"])
    fg = truth["mask"][:] if mask is None else np.asarray(mask, bool)
    px = np.flatnonzero(fg)
    L = min(max_lines, n)
    out = {k: np.zeros((len(px), c, L), dt) for k, dt in
           (("row_index", np.int32), ("row_weight", np.float32), ("col_index", np.int32), ("col_weight", np.float32))}
    R = marginal_operators(n)
    for ch in range(c):
        m = (acq.transport(ch)[px] @ R).toarray()
        for axis, cols in (("row", slice(1, n + 1)), ("col", slice(n + 1, None))):
            idx, val = weights.top(weights.normalise_threshold(m[:, cols], threshold), L)
            out[f"{axis}_index"][:, ch], out[f"{axis}_weight"][:, ch] = idx, val
    return EnvironmentMatte(mask=fg, F=truth["F"][:], rho=truth["rho"][:], pixels=px.astype(np.int64), **out,
                            residual=np.zeros((len(px), c, 2), np.float32),
                            capped=np.zeros((len(px), c, 2), bool), n=n,
                            channels=list(acq.manifest["channels"]),
                            meta={"method": "separable-oracle", "threshold": threshold})
