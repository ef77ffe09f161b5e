"""The cores this process may run on: the default size of every pool envmatte starts."""

from __future__ import annotations

import os


def usable_cores() -> int:
    """The cores this process may use: its affinity mask where the system has one (``taskset``, a
    container's CPU set, a batch scheduler's allocation), else every core; at least 1."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
