"""How far the frames leave a pixel's transport undetermined: an oracle floor under every method's score.

For a row family Eq. (1) reads ``C(t) - F = sum_r v(r) B(f_r, t, phi_p(r))`` with ``v = rho W_row`` the
row marginal (``extract.coherent.line_patterns`` gives ``B`` for every frame that shows the axis's lines:
frequencies, stripes, the solid frame). Every non-negative ``v`` that reproduces those frames is a transport
the capture cannot tell from the true one: the row frames see only the row marginal, the column frames only
the column marginal, the solid frame fixes their common mass, and a product of two such marginals is a
transport that gives exactly the same photographs.

:func:`farthest_marginal` finds, for one pixel and axis, such a ``v`` as far from the truth ``t`` (1-D
Wasserstein, the metric of :mod:`evaluate.transport_metrics`) as linear programs can reach: maximise
``sum_r f(r) v(r)`` subject to ``|B v - y| <= tol`` and ``v >= 0`` (light only within ``pad`` texels of the
truth's own rows, so the alternative lies where the truth does), first with ``f`` the distance to the truth's
support, then with ``f`` the Kantorovich dual of the current ``W1(v, t)`` (``f(s) = sum_{r >= s}
sign(CDF_v - CDF_t)(r)``, 1-Lipschitz): each step's ``W1(v', t) >= sum f (v' - t) >= sum f (v - t) = W1(v, t)``,
an ascent. ``tol`` is twice the truth's own residual on the stored frames plus ``1e-7`` of their range: the
alternatives reproduce the frames as well as the true transport does, to float32's last digits.

The floor: where ``D = W1(v_row, t_row) + W1(v_col, t_col)``, any estimate ``e`` from these frames has
``W1(e, t) + W1(e, v) >= D`` (the triangle inequality), so in one of the two scenes, both consistent with
every photograph, it is off by at least ``D / 2``; the same for the misplaced weight (total variation is a
metric too). A pixel whose ``D`` exceeds twice the 5-texel mark is over it for every method in one of them.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

from .transport_metrics import wasserstein_1d

#: The alternatives' light stays within this many texels of the truth's rows.
PAD = 32
#: Ascent steps after the first linear program.
STEPS = 2


def _w1(a: np.ndarray, b: np.ndarray) -> float:
    return float(wasserstein_1d(a[None] / a.sum(), b[None] / b.sum())[0])


def _tv(a: np.ndarray, b: np.ndarray) -> float:
    return float(0.5 * np.abs(a / a.sum() - b / b.sum()).sum())


def _extreme(B: np.ndarray, y: np.ndarray, tol: float, f: np.ndarray) -> np.ndarray | None:
    """``argmax f . v`` over ``v >= 0`` with ``|B v - y| <= tol`` (HiGHS; slacks bounded by ``tol``)."""
    M, J = B.shape
    res = linprog(-np.concatenate([f, np.zeros(M)]), A_eq=np.hstack([B, np.eye(M)]), b_eq=y,
                  bounds=[(0, None)] * J + [(-tol, tol)] * M, method="highs-ds")
    return res.x[:J] if res.status == 0 else None


def farthest_marginal(B: np.ndarray, y: np.ndarray, truth: np.ndarray, *, pad: int = PAD, steps: int = STEPS,
                      tol: float | None = None) -> tuple[np.ndarray, float]:
    """A non-negative marginal that reproduces frames ``y ~ B v`` as well as ``truth`` does, far from it.

    Parameters
    ----------
    B : (M, n) array
        Each frame's pattern value on each line (``extract.coherent.line_patterns``).
    y : (M,) array
        The frames minus ``F``.
    truth : (n,) array
        The true marginal (non-negative, not all zero).
    pad, steps, tol
        The window around the truth's lines, the ascent steps, and the frames' tolerance (default: twice the
        truth's own largest residual plus ``1e-7`` of ``max |y|``).

    Returns
    -------
    (world, w1) : the alternative marginal over all ``n`` lines (in ``truth``'s units: ``B @ world``
    reproduces ``y`` to ``tol``) and its 1-D Wasserstein distance (texels) from ``truth``, both normalised to
    sum 1 for the distance. ``truth`` itself (``w1 = 0``) where no program finds another.
    """
    n = B.shape[1]
    S = np.flatnonzero(truth > 0)
    if not len(S):
        msg = "farthest_marginal needs a truth with light on some line"
        raise ValueError(msg)
    if tol is None:
        tol = 2 * float(np.abs(B @ truth - y).max()) + 1e-7 * float(np.abs(y).max())
    cols = np.arange(max(0, S[0] - pad), min(n, S[-1] + pad + 1))
    f = np.abs(cols[:, None] - S[None]).min(axis=1).astype(float)  # first: weight off the truth's lines
    best, best_w1 = truth.astype(float), 0.0
    for _ in range(1 + steps):
        v = _extreme(B[:, cols], y, tol, f)
        if v is None or v.sum() <= 0:
            break
        world = np.zeros(n)
        world[cols] = v
        d = _w1(world, truth)
        if d <= best_w1 + 1e-9:
            break
        best, best_w1 = world, d
        g = np.sign(np.cumsum(world / world.sum() - truth / truth.sum()))
        f = np.cumsum(g[::-1])[::-1][cols]  # the Kantorovich dual of W1(world, truth)
    return best, best_w1


def pixel_ambiguity(patterns: dict, y: dict, truth: dict, **kw) -> dict:
    """:func:`farthest_marginal` on both axes of one pixel: ``{"w1": D, "misplaced": ..., "support": ...}``.

    ``patterns``, ``y`` and ``truth`` map ``"row"`` and ``"col"`` to the axis's ``B``, frames and true
    marginal. ``misplaced`` is the total-variation distance of the two scenes' marginals, averaged over the
    axes as ``evaluate.transport_metrics`` does; ``support`` the larger true support.
    """
    w1 = tv = 0.0
    for axis in ("row", "col"):
        world, d = farthest_marginal(patterns[axis], y[axis], truth[axis], **kw)
        w1, tv = w1 + d, tv + 0.5 * _tv(world, truth[axis])
    return {"w1": w1, "misplaced": tv, "support": max(int((truth[a] > 0).sum()) for a in ("row", "col"))}
