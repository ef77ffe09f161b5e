"""What a sweep reports, declared: every metric (its column, unit, direction, where it shows) and every
per-scene figure (its renderer, caption and when it applies; the figures' own registry,
:data:`evaluate.figures.FIGURES`, sits beside their renderers).

The report (:mod:`evaluate.report`) builds its tables and figures from these registries alone, so a new
metric or figure is one entry: a plug-in registers a :class:`Metric` with a ``compute`` function (or a
:class:`Figure`) under the ``envmatte.metrics`` / ``envmatte.figures`` entry-point groups, or with
``METRICS.register`` in-process, and its column reaches ``results.parquet``, the run tables and, if it
asks, Table 2, without an edit to the report.

The built-in metrics share their work (one set of composites, one oracle per truth), so
:func:`evaluate.metrics.evaluate` computes them together; their entries declare them (``compute=None``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from envmatte.registry import Registry


@dataclass(frozen=True)
class Metric:
    """One number (or list) per run.

    Attributes
    ----------
    name : str
        Its column in the results table.
    heading : str
        Its column's heading in Table 2 (the run tables show ``name``).
    doc : str
        One line: what it measures.
    unit : str
        ``""`` for a ratio or an MSE of unit intensities; ``"px"``, ``"s"``, ``"min"``, ...
    lower_is_better : bool or None
        None where neither is (a count of images).
    table : bool
        A column of each scene's run table in the report.
    table2 : {None, 'mean', 'first'}
        How Table 2 summarises it over a run's scenes (None: not in Table 2).
    cost : bool
        What the run costs (images, minutes, seconds) rather than how well it does: Table 2 shows costs first.
    compute : callable, optional
        ``compute(matte, acquisition) -> value`` (a float, int or list of floats) for a plug-in metric;
        None for the built-ins :func:`evaluate.metrics.evaluate` computes together.
    """

    name: str
    heading: str
    doc: str
    unit: str = ""
    lower_is_better: bool | None = True
    table: bool = True
    table2: str | None = None
    compute: Callable | None = None
    cost: bool = False

    def __post_init__(self):
        if self.table2 not in (None, "mean", "first"):
            msg = f"metric {self.name!r}: table2 must be None, 'mean' or 'first', got {self.table2!r}"
            raise ValueError(msg)


@dataclass(frozen=True)
class Figure:
    """One figure per scene of the report's index page.

    Attributes
    ----------
    name : str
        Its file is ``SCENE-NAME.png``.
    caption : str
    render : callable
        ``render(rows, scene) -> png bytes`` from the results table alone.
    applies : callable, optional
        ``applies(rows, scene) -> bool``: drawn only where it says so (default: always).
    """

    name: str
    caption: str
    render: Callable
    applies: Callable | None = None


def _m(name, heading, doc, unit="", lower=True, table=True, table2=None, cost=False) -> Metric:
    return Metric(name, heading, doc, unit, lower, table, table2, cost=cost)


#: The built-in metrics, in the order the run tables show them.
BUILTIN_METRICS = (
    _m("mse", "MSE", "composites over the checkerboards against the truth (Section 5.1)", table2="mean"),
    _m("image_mse", "image MSE", "composites over the test image against the truth", table2="mean"),
    _m("colour_mse", "colour MSE", "composites over the colour backdrops (colour captures)"),
    _m("psnr", "PSNR", "of the checkerboard MSE", "dB", lower=False, table2="mean"),
    _m("noise_floor_mse", "noise floor", "the truth's own Monte Carlo noise, as an MSE"),
    _m("oracle_mse", "separable oracle", "the best row-times-column matte of the true transport"),
    _m("oracle_threshold_mse", "oracle at T", "the separable oracle thresholded at the method's Section 4.3.2 T "
       "(0 for a method that declares none)"),
    _m("separability_mse", "separability", "the separable model against the capture itself"),
    _m("capture_mse", "capture", "the frames' own floor for any method"),
    _m("source_error_median_px", "source error median px", "where a pixel's light comes from, median error", "px",
       table2="mean"),
    _m("support_coverage", "support coverage", "share of the true transport's weight on texels the matte has",
       lower=False, table2="mean"),
    _m("transport_w1_px", "transport W1 px", "earth mover's distance of the transport, per pixel", "px",
       table2="mean"),
    _m("transport_far", "far weight", "share of weight over 5 px from the truth's"),
    _m("misplaced_weight", "misplaced weight", "weight where the truth has none", table2="mean"),
    _m("mask_iou", "mask IoU", "the mask against the truth's", lower=False, table2="mean"),
    _m("ghost_weight", "ghost weight", "a separable product's weight on cross terms the truth lacks"),
    _m("non_separable", "non-separable", "the truth's share of pixels with two regions"),
    _m("low_confidence", "low confidence", "share of pixels the method flags (EnvironmentMatte.low_confidence)"),
    _m("ambiguous", "ambiguous", "share of pixels whose rows and columns both split"),
    _m("images", "images", "backdrops the capture showed", lower=None, table=False, table2="first", cost=True),
    _m("acquisition_minutes", "acquisition minutes", "at the paper's 2 backdrops per second", "min",
       table2="first", cost=True),
    _m("extract_seconds", "extraction s", "the extraction's wall time", "s", table2="mean", cost=True),
)
METRICS = Registry("metric", {m.name: m for m in BUILTIN_METRICS}, group="envmatte.metrics", kind=Metric)

def metrics() -> list[Metric]:
    """Every registered metric: the built-ins in their order, then plug-ins."""
    return [METRICS.lookup(name) for name in METRICS]


def plugin_metrics() -> list[Metric]:
    """The metrics with a function of their own (computed one by one after the built-ins)."""
    return [m for m in metrics() if m.compute is not None]


def table2() -> list[tuple[str, str, str]]:
    """Table 2's columns: ``(heading, column, summary over scenes)``, the costs first."""
    shown = [m for m in metrics() if m.table2]
    return [(m.heading, m.name, m.table2) for m in sorted(shown, key=lambda m: not m.cost)]
