"""Checking an acquisition manifest on open: every frame entry, with a message naming the frame and the rule."""

from __future__ import annotations

from envmatte.errors import AcquisitionError
from envmatte.registry import check_format

FORMAT = "envmatte-acquisition"
VERSION = 1
#: The backdrop families (docs/acquisition-format.md's table: tests/test_acquisition.py holds them equal).
FAMILIES = {"black", "solid", "stripes", "frequency", "blocks", "sweep", "haar", "ramp", "checkerboard", "natural"}


def _int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and v == v and abs(v) != float("inf")


#: Per family: each key an entry needs, and the rule its value must meet (a predicate, its description).
NEEDS = {
    "stripes": {"axis": (lambda v: v in ("row", "col"), "'row' or 'col'"), "level": (_int, "an integer")},
    "frequency": {"axis": (lambda v: v in ("row", "col", "diag", "anti"), "'row', 'col', 'diag' or 'anti'"),
                  "k": (_int, "an integer"),
                  "phase_setting": (_int, "an integer"),
                  "phases_deg": (lambda v: isinstance(v, list) and all(map(_number, v)), "a list of numbers"),
                  "t": (_int, "an integer"), "N": (_int, "an integer")},
    "blocks": {"blocks": (lambda v: _int(v) and v > 0, "a positive integer"), "seed": (_int, "an integer"),
               "t": (_int, "an integer")},
    "sweep": {"angle": (lambda v: v in (0, 45, 90, 135), "0, 45, 90 or 135"), "position": (_number, "a number"),
              "width": (lambda v: _number(v) and v > 0, "a positive number")},
    "haar": {"level": (_int, "an integer"), "row": (_int, "an integer"), "col": (_int, "an integer"),
             "kind": (lambda v: isinstance(v, str), "a string")},
    "checkerboard": {"size": (lambda v: _int(v) and v > 0, "a positive integer")},
    "natural": {"seed": (_int, "an integer"), "t": (_int, "an integer")},
}
#: Optional keys every family may carry, and their rules.
OPTIONAL = {"f_offset": (_int, "an integer"), "levels": (lambda v: _int(v) and v > 0, "a positive integer"),
            "inverse": (lambda v: isinstance(v, bool), "true or false"), "value": (_number, "a number")}


def validate_manifest(m: dict, where: str) -> None:
    """Raise AcquisitionError naming the first problem in a manifest (each key's type and each frame's rules)."""
    if not isinstance(m, dict):
        raise AcquisitionError(f"{where}: a manifest is a JSON object, got {type(m).__name__}")
    check_format(m, FORMAT, VERSION, where, "acquisition", AcquisitionError)
    for key in ("width", "height", "channels", "n", "frames"):
        if key not in m:
            msg = f"{where}: manifest lacks {key!r}"
            raise AcquisitionError(msg)
    for key in ("width", "height", "n"):
        if not (_int(m[key]) and m[key] > 0):
            raise AcquisitionError(f"{where}: {key} must be a positive integer, got {m[key]!r}")
    if not (isinstance(m["channels"], list) and m["channels"] and all(isinstance(c, str) for c in m["channels"])):
        raise AcquisitionError(f"{where}: channels must be a non-empty list of names, got {m['channels']!r}")
    for part in ("frames", "reference"):
        entries = m.get(part, [])
        if not isinstance(entries, list):
            raise AcquisitionError(f"{where}: {part} must be a list of frame entries, got {type(entries).__name__}")
        for i, e in enumerate(entries):
            _check_entry(e, f"{where}: {'frame' if part == 'frames' else 'reference frame'} {i}")
    _check_frequencies(m, where)


def _check_entry(e, where: str) -> None:
    if not isinstance(e, dict):
        raise AcquisitionError(f"{where} is not a JSON object: {e!r}")
    fam = e.get("family")
    if not isinstance(fam, str) or fam not in FAMILIES:
        raise AcquisitionError(f"{where} has unknown family {fam!r}; known: {sorted(FAMILIES)}")
    need = NEEDS.get(fam, {})
    missing = [k for k in need if k not in e]
    if missing:
        raise AcquisitionError(f"{where} ({fam}) lacks {missing}")
    for key, (ok, what) in (*need.items(), *((k, r) for k, r in OPTIONAL.items() if k in e)):
        if not ok(e[key]):
            raise AcquisitionError(f"{where} ({fam}): {key} must be {what}, got {e[key]!r}")


def _check_frequencies(m: dict, where: str) -> None:
    """Every frequency frame possible (Eq. (5): ``k`` divides ``n``, no aliasing, ``t`` in the period), and each
    family's phase setting the same in all its frames (not just its first)."""
    from . import backdrops

    n, first = m["n"], {}
    for i, e in enumerate(m["frames"]):
        if e.get("family") != "frequency":
            continue
        k, N, t = e["k"], e["N"], e["t"]
        f_offset = e.get("f_offset", backdrops.F_OFFSET)
        lines = e.get("n", 2 * n) if e["axis"] in ("diag", "anti") else n  # a diagonal family has 2n lines
        if not (_int(lines) and lines > 0):
            raise AcquisitionError(f"{where}: frame {i} (frequency): n={lines!r} lines")
        try:
            backdrops.check_regions(lines, k)
        except ValueError as err:
            raise AcquisitionError(f"{where}: frame {i} (frequency): {err}") from None
        top = f_offset + lines // int(k)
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
