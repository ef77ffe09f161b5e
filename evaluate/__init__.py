"""envmatte evaluation: matte + acquisition ground truth -> named metrics, the separable oracle, sweeps, reports."""

from .metrics import evaluate  # noqa: F401
