"""The error types every arrow shares: one base class, so the command line catches them all.

Each names the problem and the offending value in its message; the command
line prints it as ``envmatte COMMAND: error: MESSAGE`` and exits with 2.
"""

from __future__ import annotations


class EnvmatteError(ValueError):
    """Bad input to envmatte: a file, a name or a value it cannot use (the message says which)."""


class AcquisitionError(EnvmatteError):
    """An acquisition directory that is missing, malformed, inconsistent, or lacks what a method needs."""


class MatteError(EnvmatteError):
    """A matte file that is missing, corrupt, or used with a wrong background."""


class RegistryError(EnvmatteError):
    """An unknown name (the message lists the known ones), or a plug-in entry that cannot be loaded."""


class AssumptionError(EnvmatteError):
    """Data that contradict what a method assumes of the object (the message says what and how much)."""


class CaptureError(EnvmatteError):
    """Photographs or a video that do not match the capture they claim to be (count, order, exposure, format)."""


class SceneError(EnvmatteError):
    """A scene file that is malformed or names something that does not exist."""


def unknown(names, known) -> str:
    """``"'sppp' (did you mean 'spp'?), 'x'"``: unknown names, each with the nearest known one (difflib) if any."""
    import difflib

    parts = []
    for name in sorted(map(str, names)):
        near = difflib.get_close_matches(name, [str(k) for k in known], n=1, cutoff=0.6)
        parts.append(f"{name!r}" + (f" (did you mean {near[0]!r}?)" if near else ""))
    return ", ".join(parts)
