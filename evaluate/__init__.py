"""envmatte evaluation: matte + acquisition ground truth -> named metrics (and, later, sweeps and reports)."""

from .metrics import evaluate  # noqa: F401
