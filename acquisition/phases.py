"""Phase settings for ``k`` phase regions (Section 4.3.3 of the paper).

A phase setting ``q`` assigns a phase ``phi_p^q`` (degrees) to each of the
``k`` regions; ``k/2`` settings give the ``k x k`` matrix ``Q`` of Eq. (7).
"""

from __future__ import annotations

import numpy as np

#: Section 4.3.3: phases are drawn from {0, 20, ..., 340} degrees.
DEGREES = np.arange(0, 360, 20)
#: Rule 3: adjacent regions need ``|cos phi_p - cos phi_p+1| > 0.5``.
MIN_COS_STEP = 0.5
#: Rule 1: Q counts as singular above this condition number.
MAX_COND = 1e6


def n_settings(k: int) -> int:
    """Number of phase settings: ``k/2`` for ``k >= 2``, one (all zero) for ``k = 1``."""
    return 1 if k == 1 else k // 2


def phase_matrix(settings) -> np.ndarray:
    """The matrix ``Q`` of Eq. (7) from phase settings.

    Parameters
    ----------
    settings : array_like, shape (k/2, k)
        Phases in degrees; row ``q`` is setting ``q``, column ``p`` region ``p``.

    Returns
    -------
    ndarray, shape (k, k)
        Cosines of all settings stacked above their sines.

    Notes
    -----
    Eq. (7): :math:`Q \\alpha = \\epsilon` with rows
    :math:`\\cos\\varphi^q_p` (q = 1..k/2) then :math:`\\sin\\varphi^q_p`.
    """
    phi = np.deg2rad(np.atleast_2d(np.asarray(settings, dtype=float)))
    return np.vstack([np.cos(phi), np.sin(phi)])


def check_phase_settings(settings, k: int | None = None) -> None:
    """Raise ValueError naming the first rule of Section 4.3.3 that ``settings`` break."""
    s = np.atleast_2d(np.asarray(settings, dtype=float))
    k = s.shape[1] if k is None else k
    if k == 1:
        if s.shape != (1, 1):
            msg = f"k=1 takes a single phase setting with one phase, got shape {s.shape}"
            raise ValueError(msg)
        return
    if s.shape != (k // 2, k):
        msg = f"k={k} needs {k // 2} phase settings of {k} phases each, got shape {s.shape}"
        raise ValueError(msg)
    for q, row in enumerate(s):
        if len(np.unique(np.mod(row, 360))) != k:
            msg = f"phase setting {q} repeats a degree (rule 2 of Section 4.3.3): {row.tolist()}"
            raise ValueError(msg)
        step = np.abs(np.diff(np.cos(np.deg2rad(row))))
        if np.any(step <= MIN_COS_STEP):
            p = int(np.argmax(step <= MIN_COS_STEP))
            msg = (
                f"phase setting {q}: regions {p} and {p + 1} have |cos phi_p - cos phi_p+1| = "
                f"{step[p]:.3f} <= {MIN_COS_STEP} (rule 3 of Section 4.3.3): {row.tolist()}"
            )
            raise ValueError(msg)
    cond = np.linalg.cond(phase_matrix(s))
    if not np.isfinite(cond) or cond > MAX_COND:
        msg = f"phase settings give a singular Q (condition number {cond:.3g}; rule 1 of Section 4.3.3): {s.tolist()}"
        raise ValueError(msg)


def _draw_setting(k: int, rng: np.random.Generator, max_tries: int):
    """One setting of ``k`` distinct degrees obeying rules 2 and 3, or None."""
    for _ in range(max_tries):
        row = rng.choice(DEGREES, size=k, replace=False).astype(float)
        if np.all(np.abs(np.diff(np.cos(np.deg2rad(row)))) > MIN_COS_STEP):
            return row
    return None


#: Valid draws among which the best-conditioned ``Q`` is kept (see :func:`draw_phase_settings`).
CANDIDATES = 64


def draw_phase_settings(k: int, rng: np.random.Generator, max_tries: int = 10_000,
                        candidates: int = CANDIDATES) -> np.ndarray:
    """Draw phase settings from {0, 20, ..., 340} obeying the three rules; keep the best-conditioned.

    Each setting is drawn until it obeys rules 2 and 3 on its own, then the
    whole set is redrawn until ``Q`` is non-singular (rule 1): the paper's
    rejection sampling, ordered so that k = 8 takes milliseconds. Of
    ``candidates`` valid sets the one with the smallest condition number of
    ``Q`` is returned: rule 1 only asks for a non-singular ``Q``, but phase
    inference (Eq. (8)) amplifies noise by up to ``cond(Q)``, which a single
    valid draw can leave far from 1 (k = 4, seed 0: 18.8, the best of 64: 1.66;
    ``benchmarks/camera_noise.py``). ``candidates = 1`` is the paper's plain
    rejection sampling.

    Returns
    -------
    ndarray, shape (max(1, k/2), k)
        Phases in degrees.
    """
    if k == 1:
        return np.zeros((1, 1))
    if k > len(DEGREES):
        msg = f"k={k} regions need {k} distinct phases but only {len(DEGREES)} degrees exist in {{0, 20, ..., 340}}"
        raise ValueError(msg)
    if int(candidates) < 1:
        msg = f"candidates must be >= 1, got {candidates}"
        raise ValueError(msg)
    best, best_cond = None, np.inf
    found = 0
    for _ in range(max_tries):
        rows = [_draw_setting(k, rng, max_tries) for _ in range(k // 2)]
        if any(r is None for r in rows):
            break
        s = np.stack(rows)
        try:
            check_phase_settings(s, k)
        except ValueError:
            continue
        cond = float(np.linalg.cond(phase_matrix(s)))
        if cond < best_cond:
            best, best_cond = s, cond
        found += 1
        if found >= candidates:
            break
    if best is None:
        msg = f"no valid phase settings for k={k} found in {max_tries} draws"
        raise RuntimeError(msg)
    return best
