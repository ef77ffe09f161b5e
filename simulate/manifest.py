"""Checking an acquisition manifest on open: every frame entry, with a message naming the frame and the rule."""

from __future__ import annotations

from envmatte.errors import AcquisitionError
from envmatte.registry import check_format

FORMAT = "envmatte-acquisition"
VERSION = 1
FAMILIES = {"black", "solid", "stripes", "frequency", "blocks", "sweep", "haar", "ramp", "checkerboard", "image"}


def validate_manifest(m: dict, where: str) -> None:
    """Raise AcquisitionError naming the first problem in a manifest."""
    check_format(m, FORMAT, VERSION, where, "acquisition", AcquisitionError)
    for key in ("width", "height", "channels", "n", "frames"):
        if key not in m:
            msg = f"{where}: manifest lacks {key!r}"
            raise AcquisitionError(msg)
    for i, e in enumerate(m["frames"]):
        fam = e.get("family")
        if fam not in FAMILIES:
            msg = f"{where}: frame {i} has unknown family {fam!r}; known: {sorted(FAMILIES)}"
            raise AcquisitionError(msg)
        need = {"stripes": ("axis", "level"), "frequency": ("axis", "k", "phase_setting", "phases_deg", "t", "N"),
                "blocks": ("blocks", "seed", "t"), "sweep": ("angle", "position", "width"),
                "haar": ("level", "row", "col", "kind"),
                "checkerboard": ("size",)}.get(fam, ())
        missing = [k for k in need if k not in e]
        if missing:
            msg = f"{where}: frame {i} ({fam}) lacks {missing}"
            raise AcquisitionError(msg)
    _check_frequencies(m, where)


def _check_frequencies(m: dict, where: str) -> None:
    """Every frequency frame possible (Eq. (5): ``k`` divides ``n``, no aliasing, ``t`` in the period), and each
    family's phase setting the same in all its frames (not just its first)."""
    from . import backdrops

    n, first = int(m["n"]), {}
    for i, e in enumerate(m["frames"]):
        if e.get("family") != "frequency":
            continue
        k, N, t = e["k"], e["N"], e["t"]
        f_offset = e.get("f_offset", backdrops.F_OFFSET)
        try:
            backdrops.check_regions(n, k)
        except ValueError as err:
            raise AcquisitionError(f"{where}: frame {i} (frequency): {err}") from None
        top = f_offset + n // int(k)
        if not (isinstance(N, int) and N > 2 * top):
            msg = (f"{where}: frame {i} (frequency): period N={N!r} aliases its highest frequency f_offset + n/k = {top}"
                   f" (needs N > 2 (f_offset + n/k) = {2 * top})")
            raise AcquisitionError(msg)
        if not (isinstance(t, int) and 0 <= t < N):
            raise AcquisitionError(f"{where}: frame {i} (frequency): frame id t={t!r} outside the period 0..{N - 1}")
        if len(e["phases_deg"]) != k:
            msg = f"{where}: frame {i} (frequency): {len(e['phases_deg'])} phases for k={k} regions"
            raise AcquisitionError(msg)
        key = (e["axis"], e["phase_setting"])
        j = first.setdefault(key, i)
        f = m["frames"][j]
        for name in ("phases_deg", "k", "N", "f_offset"):
            if e.get(name) != f.get(name):
                msg = (f"{where}: frame {i} ({e['axis']} family, phase setting {e['phase_setting']}) has "
                       f"{name}={e.get(name)!r} but the family's first frame {j} has {f.get(name)!r}")
                raise AcquisitionError(msg)
