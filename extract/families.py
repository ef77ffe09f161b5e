"""Frequency families of an acquisition: frames grouped by axis and phase setting.

A family is every frequency frame with one ``axis`` (row- or column-based
patterns) and one ``phase_setting`` ``q``; its frame ids ``t`` form ``omega``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from envmatte.acquisition.phases import check_phase_settings, phase_matrix
from envmatte.acquisition.store import AcquisitionError

from .operators import FrequencyOperator


@dataclass(frozen=True)
class Family:
    """Frames of one axis and phase setting, sorted by frame id."""

    axis: str
    q: int
    phases_deg: tuple
    k: int
    N: int
    n: int
    f_offset: int
    index: np.ndarray  # positions in the acquisition's frame stack
    omega: np.ndarray  # frame ids t, sorted

    @property
    def freqs(self) -> np.ndarray:
        """The band ``f_offset + 1 .. f_offset + n/k`` (Section 5)."""
        return self.f_offset + 1 + np.arange(self.n // self.k)

    @property
    def M(self) -> int:
        return len(self.omega)

    @cached_property
    def operator(self) -> FrequencyOperator:
        """Eq. (3)'s :class:`~extract.operators.FrequencyOperator` of these frames, built once: its Gram matrix
        and tables then serve every batch of pixels."""
        return FrequencyOperator(self.omega, self.freqs, self.N)

    @property
    def complete(self) -> bool:
        """True when every frame id ``0..N-1`` was captured (what the DFT method needs)."""
        return self.M == self.N and np.array_equal(self.omega, np.arange(self.N))


def families(entries: list[dict]) -> dict[str, list[Family]]:
    """Frequency families per axis (``'row'``, ``'col'``), settings in order ``q = 0, 1, ...``.

    Raises
    ------
    AcquisitionError
        If frequency frames disagree on ``k``, ``N``, ``n`` or ``f_offset``, a family
        repeats a frame id, a setting is missing, or an axis is absent.
    """
    # row and column families only: diagonal ones (other lines, another period) are a separate model's
    freq = [(i, e) for i, e in enumerate(entries) if e.get("family") == "frequency" and e.get("axis") in ("row", "col")]
    if not freq:
        msg = "the acquisition has no frequency frames (family 'frequency'): nothing to extract a matte from"
        raise AcquisitionError(msg)
    shared = {key: {e[key] if key != "f_offset" else e.get("f_offset", 10) for _, e in freq}
              for key in ("k", "N", "n", "f_offset")}
    for key, values in shared.items():
        if len(values) != 1:
            msg = f"frequency frames disagree on {key}: {sorted(values)}"
            raise AcquisitionError(msg)
    k, N, n, f_offset = (next(iter(shared[key])) for key in ("k", "N", "n", "f_offset"))
    out = {}
    for axis in ("row", "col"):
        groups = {}
        for i, e in freq:
            if e["axis"] == axis:
                groups.setdefault(int(e["phase_setting"]), []).append((int(e["t"]), i, tuple(e["phases_deg"])))
        expected = list(range(1 if k == 1 else k // 2))
        if sorted(groups) != expected:
            msg = f"{axis}-based frames have phase settings {sorted(groups)}, k={k} needs {expected}"
            raise AcquisitionError(msg)
        fams = []
        for q in expected:
            items = sorted(groups[q])
            t = np.array([x[0] for x in items])
            if len(np.unique(t)) != len(t):
                msg = f"{axis}-based family q={q} repeats frame ids"
                raise AcquisitionError(msg)
            if t.min() < 0 or t.max() >= N:
                msg = f"{axis}-based family q={q} has frame ids outside 0..{N - 1}"
                raise AcquisitionError(msg)
            fams.append(Family(axis, q, items[0][2], k, N, n, f_offset,
                               np.array([x[1] for x in items]), t))
        out[axis] = fams
    return out


def phase_q(fams: list[Family]) -> np.ndarray | None:
    """``Q`` of Eq. (7) for an axis's families (None for ``k = 1``), checked against Section 4.3.3."""
    k = fams[0].k
    if k == 1:
        return None
    settings = np.array([f.phases_deg for f in fams], dtype=float)
    check_phase_settings(settings, k)
    return phase_matrix(settings)
