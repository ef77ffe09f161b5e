"""Acquisition -> environment matte: the one public arrow of ``extract``.

:func:`extract` is the same short sequence for every method: open the
acquisition, look the method up in the registry, check its parameters and
that the acquisition holds what it needs, find the foreground, hand both to
the method's extractor, and record what was done.
"""

from __future__ import annotations

import time
from contextlib import ExitStack

import numpy as np

from envmatte.acquisition.store import Acquisition, open_acquisition

from . import mask as mask_mod
from .matte import EnvironmentMatte
from .methods import DEFAULT_METHOD, get_method
from .stream import BATCH, check_workers, compute_mask, running


def foreground(acq: Acquisition, mask: str | np.ndarray = "stripes",
               threshold: float = mask_mod.MASK_THRESHOLD) -> np.ndarray:
    """The pixels to extract: the stripe mask of Section 3 (``'stripes'``), every pixel (``'all'``), or a given mask."""
    h, w, _ = acq.shape
    if isinstance(mask, str):
        if mask == "stripes":
            return compute_mask(acq, threshold)
        if mask == "all":
            return np.ones((h, w), dtype=bool)
        msg = f"mask must be 'stripes', 'all' or a boolean array, got {mask!r}"
        raise ValueError(msg)
    fg = np.asarray(mask, dtype=bool)
    if fg.shape != (h, w):
        msg = f"mask has shape {fg.shape}, the acquisition's images are {(h, w)}"
        raise ValueError(msg)
    return fg


def extract(acquisition, method: str = DEFAULT_METHOD, mask: str | np.ndarray = "stripes",
            mask_threshold: float = mask_mod.MASK_THRESHOLD, progress: bool = True, workers: int | None = None,
            batch: int = BATCH, scheduler=None, **params) -> EnvironmentMatte:
    """Extract an environment matte from an acquisition.

    Parameters
    ----------
    acquisition : path or Acquisition
    method : str
        A registered method (``envmatte methods``: ``'qian'``, the paper's CS
        method, any ``M``; ``'dft'``, Zhu & Yang's, all ``N`` frames) or a
        ``module:ATTR`` / ``file.py:ATTR`` reference to a user's own.
    mask : 'stripes', 'all' or ndarray of bool
        The stripe mask of Section 3, every pixel, or a given mask.
    mask_threshold : float
        Intensity difference that marks a pixel as changed by the object.
    progress : bool
        A progress bar over the foreground pixels.
    workers : int, optional
        Pixel batches solved in parallel threads (default: all cores).
    batch : int
        Most foreground pixels solved together.
    scheduler : str or dask.distributed.Client, optional
        Solve on a Dask cluster (``'tcp://HOST:8786'``; :mod:`extract.cluster`): a task per pixel
        block, each reading its own chunks of the acquisition, which the workers must reach at the
        same path. The matte is the local run's (up to what batching changes: :mod:`extract.cluster`).
        ``workers`` is then the cluster's, not given here.
    **params
        The method's extract parameters (``envmatte methods --long``): for
        ``qian`` ``solver`` (``'dgs'``), ``threshold`` (the paper's 0.5),
        ``max_lines``, ``solver_options`` and ``noise_model`` (``'estimate'``,
        the default: the camera noise estimated from the frames stops the
        solver at the noise level; a sensor table or a standard deviation
        gives it instead; None fits until the residual stops falling). A parameter the method does not
        take is an error, never ignored.

    Returns
    -------
    EnvironmentMatte
        ``meta`` records the method, its parameters, the frames used and the timings.

    Raises
    ------
    RegistryError
        For an unknown method or a parameter it does not take.
    AcquisitionError
        If the acquisition lacks what the method needs (the message says what).
    """
    t_start = time.perf_counter()
    acq = acquisition if isinstance(acquisition, Acquisition) else open_acquisition(acquisition)
    entry = get_method(method)
    if workers is not None:
        check_workers(workers)  # before any work: a bad count is the caller's mistake, not a run's failure
        if scheduler is not None:
            msg = "workers counts this machine's cores; a cluster's (scheduler) are its own: give one or the other"
            raise ValueError(msg)
    options = entry.options(params)
    entry.needs(acq)
    with ExitStack() as stack:
        cluster = {}
        if scheduler is not None:
            from . import cluster as cluster_mod  # lazy: dask.distributed only for a cluster run

            try:
                client = cluster_mod.connect(scheduler)
            except (OSError, TimeoutError) as err:
                msg = f"cannot reach the Dask scheduler at {scheduler!r}: {err}"
                raise ValueError(msg) from err
            if client is not scheduler:
                stack.callback(client.close)
            stack.enter_context(running(cluster_mod.DaskRunner(client)))
            cluster = {"cluster": {"scheduler": client.scheduler.address,
                                   "workers": len(client.nthreads())}}
        fg = foreground(acq, mask, mask_threshold)
        t_mask = time.perf_counter()
        if entry.load is not None:
            entry.load()
        t_load = time.perf_counter()
        matte = entry.extract(acq, fg, progress=progress, workers=workers, batch=batch, **options)
        t_end = time.perf_counter()
    matte.meta = {"method": entry.name, **options, **matte.meta, "acquisition": str(acq.path),
                  "foreground_pixels": int(fg.sum()), **cluster,
                  "seconds": {"mask": t_mask - t_start, "load": t_load - t_mask, "solve": t_end - t_load,
                              "total": t_end - t_start}}
    return matte
