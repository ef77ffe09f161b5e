"""Extraction methods by name: the registry, and the two frequency methods built in.

- ``qian``: Qian, Gong & Yang 2015, Eq. (3): compressive sensing on the ``M``
  captured frames of each family with a solver from :mod:`extract.solvers`
  (DGS by default).
- ``qian-coherent``: the same frames, recovered by one non-negative row-domain fit per axis over every
  phase setting and the calibration stripes, a BIC support, and the neighbours' supports where a pixel is
  at odds with them (:mod:`extract.coherent`).
- ``dft``: Zhu & Yang 2004: the DFT of all ``N`` frames of each family.
- ``duan``: Duan et al. 2011/2014: random block backdrops, DGS over blocks, coarse then fine
  (:mod:`extract.duan`).
- ``zongker``: Zongker et al. 1999: one rectangle per pixel from the stripes (:mod:`extract.stripes`).
- ``graycode``: Gray-code correspondence: one backdrop cell per pixel, stripes and their inverses.
- ``chuang``: Chuang et al. 2000: oriented Gaussians from swept stripes (:mod:`extract.chuang`);
  ``chuang-single``: their single-image mode for colourless specular objects (:mod:`extract.chuang_single`).
- ``peers``: Peers & Dutre 2003: adaptive Haar wavelets (:mod:`extract.peers`).
- ``wexler``: Wexler, Fitzgibbon & Zisserman 2002: a few natural backdrops, each pixel a MAP mixture of
  texels (:mod:`extract.wexler`).

Each entry (:class:`envmatte.registry.Method`) declares its backdrop plan,
its parameters, what an acquisition must hold, and its extractor; plug-ins
join through the ``envmatte.methods`` entry-point group or a ``module:ATTR``
/ ``file.py:ATTR`` reference in place of a name (``docs/methods.md``).
"""

from __future__ import annotations

from envmatte.acquisition import backdrops, phases
from envmatte.acquisition.plan import (
    make_block_plan,
    make_plan,
    make_ramp_plan,
    make_stripe_plan,
)
from envmatte.errors import EnvmatteError
from envmatte.registry import Method, Parameter, Published, Registry

from .cells import CELLS
from .chuang import PARAMETERS as CHUANG_PARAMETERS
from .chuang import extract_gaussians, sweep_frames, sweep_plan
from .chuang_lm import load_kernels as load_chuang_kernels
from .chuang_single import extract_single, ramp_frame
from .coherent import GAMMA, extract_coherent
from .diagonal import check_axes, check_refit, diagonal_plan, extract_diagonal, frame_profiles
from .duan import block_families, extract_blocks
from .frequency import check_families, extract_lines
from .params import (
    CANDIDATES,
    EBIC_GAMMA,
    LINES,
    NOISE_MODEL,
    SECTION_T,
    SIGMA,
    SOLVER,
    SOLVER_OPTIONS,
    THRESHOLD,
    K,
    O,
    check_fraction,
    check_positive,
    noise_stop,
    sensor_model,
)
from .peers import extract_wavelets, haar_frames
from .peers_queue import PEERS_PARAMETERS, peers_plan
from .peers_queue import refine as refine_haar
from .solvers.dgs import load_kernels
from .stream import ambient_frames
from .stripes import extract_correspondences, extract_rectangles, stripe_frames
from .transforms import dft_transform, full_sigma, qian_transform  # noqa: F401  (full_sigma: part of this module's interface)
from .wexler import PARAMETERS as WEXLER_PARAMETERS
from .wexler import extract_natural, natural_frames, natural_plan


def _qian_plan(n: int, seed: int = 0, k: int = 2, sigma: float = 0.1, o: int = backdrops.DEFAULT_O,
               phase_candidates: int = phases.CANDIDATES):
    return make_plan(n, k, sigma, seed=seed, o=o, phase_candidates=phase_candidates)


def _dft_plan(n: int, seed: int = 0, k: int = 2, o: int = backdrops.DEFAULT_O,
              phase_candidates: int = phases.CANDIDATES):
    return make_plan(n, k, full_sigma(n, k), seed=seed, o=o, phase_candidates=phase_candidates)


def _qian(acq, fg, *, solver, threshold, max_lines, solver_options, noise_model, progress=True, workers=None,
          batch=None):
    model = sensor_model(acq, noise_model, fg)
    stop = noise_stop(model)
    matte = extract_lines(acq, fg, qian_transform(solver, **(solver_options or {})), threshold=threshold,
                          max_lines=max_lines, noise=stop, desc=f"extracting (qian/{solver})",
                          progress=progress, workers=workers, batch=batch)
    matte.meta["noise_model"] = None if model is None else model.record()
    return matte


def _dft(acq, fg, *, threshold, max_lines, progress=True, workers=None, batch=None):
    return extract_lines(acq, fg, dft_transform, threshold=threshold, max_lines=max_lines, desc="extracting (dft)",
                         progress=progress, workers=workers, batch=batch)


QIAN = Method(
    name="qian", paper="Qian, Gong & Yang, ICCV 2015 (frequency-based environment matting by compressive sensing)",
    captures="cosine row/column backdrops, M of the period's N frame ids per family and phase setting",
    parameters=(K, SIGMA, O, CANDIDATES,
                SOLVER, THRESHOLD, LINES, SOLVER_OPTIONS, NOISE_MODEL),
    plan=_qian_plan, needs=lambda acq: check_families(acq, method="qian"), extract=_qian,
    assumes="row times column (separable) transport, each sparse in frequency; k phase regions",
    load=load_kernels, marginals=True,
    # the seed paper's own counts: m = sigma 2n frequency frames (Table 1's 400 / 600 / 800, Fig. 3's 320); its
    # run-times are Table 1's extraction seconds on the goblet (Table 2 says "see Table 1")
    published=(Published("the seed paper's Table 2 (Ours) and Table 1, k = 2", {"k": 2, "sigma": 400 / 2048}, 1024,
                         400, "19.1 s (Table 1, goblet)", "Multi-pixel mapping, fast acquisition & extraction"),
               Published("the seed paper's Table 1, k = 4", {"k": 4, "sigma": 600 / 2048}, 1024, 600,
                         "16.4 s (Table 1, goblet)"),
               Published("the seed paper's Table 1, k = 8", {"k": 8, "sigma": 800 / 2048}, 1024, 800,
                         "14.4 s (Table 1, goblet)"),
               Published("the seed paper's Fig. 3, k = 2", {"k": 2, "sigma": 320 / 2048}, 1024, 320)))

DFT = Method(
    name="dft", paper="Zhu & Yang, Pacific Graphics 2004 (frequency-based environment matting) at k = 1; at k = 2 "
                      "(the default) the seed paper's phase-augmented DFT (Qian, Gong & Yang 2015, Fig. 4)",
    captures="cosine row/column backdrops, every one of the period's N frame ids per family and phase setting",
    parameters=(K, O, CANDIDATES, THRESHOLD, LINES),
    plan=_dft_plan, needs=lambda acq: check_families(acq, complete=True, method="dft"), extract=_dft,
    assumes="row times column (separable) transport; every frame captured", marginals=True,
    # (the seed paper's counts: "at least 4n" for Zhu & Yang, Section 4.2 and Table 2; Fig. 4's DFT at k = 2)
    published=(Published("Zhu & Yang 2004, the seed paper's Table 2 (Frequency [19])", {"k": 1}, 1024, 4096,
                         "5-10 mins", "Multi-pixel mapping, slow acquisition"),
               Published("the seed paper's DFT at k = 2 (Fig. 4)", {"k": 2}, 1024, 2120)))


def _coherent(acq, fg, *, max_lines, noise_model, ebic_gamma=GAMMA, progress=True, workers=None,
              batch=None):
    model = sensor_model(acq, noise_model, fg)
    stop = noise_stop(model)
    matte = extract_coherent(acq, fg, max_lines=max_lines, noise=stop, progress=progress, workers=workers,
                             batch=batch, gamma=ebic_gamma)
    matte.meta["noise_model"] = None if model is None else model.record()
    return matte


QIAN_COHERENT = Method(
    name="qian-coherent", paper="Qian, Gong & Yang's acquisition (ICCV 2015), recovered beyond its heuristics "
                                "(envmatte)",
    captures=QIAN.captures,
    parameters=(K, SIGMA, O, CANDIDATES,
                LINES, NOISE_MODEL, EBIC_GAMMA),
    plan=_qian_plan, needs=lambda acq: check_families(acq, method="qian-coherent"), extract=_coherent,
    assumes="row times column (separable) transport, non-negative and sparse, continuing the neighbours'",
    marginals=True)


def frames_needed(*checks):
    """A ``needs``: the black and solid frames (F, rho), then each ``check(entries)`` of the method's own frames."""
    def needs(acq) -> None:
        ambient_frames(acq.entries)
        for check in checks:
            check(acq.entries)
    return needs


def _duan(acq, fg, *, threshold, coarse_threshold, max_coarse, max_boxes, solver_options, noise_model,
          progress=True, workers=None, batch=None):
    model = sensor_model(acq, noise_model, fg)
    stop = noise_stop(model)
    matte = extract_blocks(acq, fg, threshold=threshold, coarse_threshold=coarse_threshold, max_coarse=max_coarse,
                           max_boxes=max_boxes, solver_options=solver_options, noise=stop, progress=progress,
                           workers=workers, batch=batch)
    matte.meta["noise_model"] = None if model is None else model.record()
    return matte


DUAN = Method(
    name="duan", paper="Duan, Cai & Zheng, The Visual Computer 2014; Duan, Cai, Zheng & Lin, ICME 2011 "
                       "(compressive environment matting)",
    captures="random on/off block backdrops: coarse_images over a coarse grid, then fine_images over its refinement",
    parameters=(Parameter("coarse", 16, "coarse blocks per side", "capture", check_positive("coarse")),
                Parameter("fine", 8, "fine blocks per coarse block side (coarse x fine must divide n)", "capture",
                          check_positive("fine")),
                Parameter("coarse_images", 40, "random patterns over the coarse grid", "capture",
                          check_positive("coarse_images")),
                Parameter("fine_images", 300, "random patterns over the fine grid", "capture",
                          check_positive("fine_images")),
                Parameter("threshold", 0.1, "fine blocks below this fraction of a pixel's strongest are dropped",
                          check=check_fraction("threshold")),
                Parameter("coarse_threshold", 0.1, "coarse blocks below this fraction of the strongest are no "
                          "candidates", check=check_fraction("coarse_threshold")),
                Parameter("max_coarse", 4, "coarse blocks refined per pixel", check=check_positive("max_coarse")),
                Parameter("max_boxes", 32, "fine blocks kept per pixel", check=check_positive("max_boxes")),
                SOLVER_OPTIONS,
                NOISE_MODEL),
    plan=lambda n, seed=0, coarse=16, fine=8, coarse_images=40, fine_images=300: make_block_plan(
        n, coarse, fine, coarse_images, fine_images, seed=seed),
    needs=frames_needed(block_families), extract=_duan,
    assumes="multi-region transport, constant over fine blocks (block assumption), sparse in blocks",
    load=load_kernels,
    published=(Published("the seed paper's Table 2 and Table 1 (Duan et al. [7, 8])", {}, 1024, 340,
                         "128.6 s (Table 1, goblet)", "Multi-region mapping, block assumption"),))

ZONGKER = Method(
    name="zongker", paper="Zongker, Werner, Curless & Salesin, SIGGRAPH 1999 (environment matting and compositing)",
    captures="the calibration's coarse-to-fine Gray-code stripes only: 2 log2(n) images (10 levels per axis at most)",
    parameters=(Parameter("window", 3, "cells each end of the interval may move per level of the search",
                          check=check_positive("window")),),
    plan=lambda n, seed=0: make_stripe_plan(n), needs=frames_needed(stripe_frames),
    extract=lambda acq, fg, *, window, **run: extract_rectangles(acq, fg, window=window, **run),
    assumes="one axis-aligned, evenly weighted rectangle per pixel (single region, block assumption)",
    # (the seed paper's 20: the stripes alone; Zongker's own capture adds the solid backdrops, as ours does)
    published=(Published("the seed paper's Table 2 (Zongker et al. [20])", {}, 1024, 20, "20 mins when n = 512",
                         "Single-region mapping, block assumption"),))

GRAYCODE = Method(
    name="graycode", paper="Gray-code correspondence with inverse patterns (the ground truth of TOM-Net, Chen et al., "
                           "CVPR 2018)",
    captures="the Gray-code stripes and their inverses: 4 log2(n) images, one backdrop cell per pixel",
    parameters=(),
    plan=lambda n, seed=0: make_stripe_plan(n, inverse=True),
    needs=frames_needed(stripe_frames, lambda entries: stripe_frames(entries, inverse=True)),
    extract=lambda acq, fg, **run: extract_correspondences(acq, fg, **run),
    assumes="one backdrop texel per pixel (a one-to-one correspondence)")

CHUANG = Method(
    name="chuang", paper="Chuang, Zongker, Hindorff, Curless, Salesin & Szeliski, SIGGRAPH 2000 (environment "
                         "matting extensions)",
    captures="a Gaussian stripe swept across the monitor horizontally, vertically and diagonally (Section 3)",
    parameters=CHUANG_PARAMETERS, plan=sweep_plan, needs=frames_needed(sweep_frames), extract=extract_gaussians,
    assumes="a sum of up to m = 3 oriented elliptical Gaussians per pixel (multi-region, smooth)",
    load=load_chuang_kernels,
    # Table 2 counts the stripes only ("O(n), 1800 images"); here 1784 of them, 1806 with the calibration
    published=(Published("the seed paper's Table 2 (Chuang et al. [5])", {}, 1024, 1800),))

CHUANG_SINGLE = Method(
    name="chuang-single", paper="Chuang, Zongker, Hindorff, Curless, Salesin & Szeliski, SIGGRAPH 2000, Section 5 "
                                "(single-image environment matting)",
    captures="one backdrop whose colour codes the position (red along the columns, green down the rows); needs a "
             "camera channel per display primary",
    parameters=(Parameter("tolerance", 0.25, "fraction of the lit foreground that may contradict the assumptions "
                          "before the extraction refuses", check=check_fraction("tolerance", closed=True)),
                Parameter("agree", 1 / 64, "how far (a fraction of the backdrop side) the stripes' cell may lie from "
                          "the colour's texel and still confirm it", check=check_fraction("agree")),
                Parameter("tint", 0.1, "largest relative spread of rho over the channels of a colourless pixel",
                          check=check_fraction("tint"))),
    plan=lambda n, seed=0: make_ramp_plan(n), needs=lambda acq: (ambient_frames(acq.entries), ramp_frame(acq)),
    extract=lambda acq, fg, *, tolerance, agree, tint, **run: extract_single(acq, fg, tolerance=tolerance,
                                                                             agree=agree, tint=tint, **run),
    assumes="a colourless, purely specular object: one backdrop point per pixel, the same in every channel",
    published=(Published("the seed paper's Table 2 (Real Time [5])", {}, 1024, 1, "2 mins",
                         "One-pixel mapping, colorless & pure specular object"),))

PEERS = Method(
    name="peers", paper="Peers & Dutre, EGSR 2003 (wavelet environment matting)",
    captures="Haar wavelet backdrops in order of importance, a priority queue fed back from the photographs so far "
             "(adaptive)",
    parameters=PEERS_PARAMETERS, plan=peers_plan, needs=frames_needed(haar_frames),
    extract=lambda acq, fg, *, leaf_threshold, **run: extract_wavelets(acq, fg, threshold=leaf_threshold, **run),
    assumes="a sparse Haar wavelet transport, piecewise constant on the finest cells recorded (adaptive)",
    refine=refine_haar,
    published=(Published("the seed paper's Table 2 (Wavelet [13])", {}, 1024, 2400, "12 hours",
                         "Multi-region mapping, adaptive acquisition"),))

WEXLER = Method(
    name="wexler", paper="Wexler, Fitzgibbon & Zisserman, EGWR 2002 (image-based environment matting)",
    captures="a few natural images (1/f statistics, seeded), no designed patterns; the backgrounds known (shown)",
    parameters=WEXLER_PARAMETERS, plan=natural_plan, needs=frames_needed(natural_frames), extract=extract_natural,
    assumes="a weighted mixture of background texels per pixel, non-negative, near its neighbours' (probabilistic)")


def check_base(name) -> None:
    """A base for ``qian-diagonal``: a method whose mattes hold row and column weights (``Method.marginals``)."""
    try:
        entry = get_method(name)
    except EnvmatteError as err:
        raise ValueError(f"base: {err}") from err
    if not entry.marginals:
        bases = ", ".join(n for n in METHODS if METHODS.lookup(n).marginals)
        msg = f"base {name!r} gives no row and column weights to start from; bases: {bases}"
        raise ValueError(msg)


def _diagonal(acq, fg, *, base, max_candidates, max_boxes, cells, refit, progress=True, workers=None, batch=None,
              **qian_options):
    """The base method's marginals (with the options it declares alike: the rest at its own defaults), then
    the diagonal refit of :func:`extract_diagonal`."""
    entry = get_method(base)
    entry.needs(acq)
    if entry.load is not None:
        entry.load()
    ours = {p.name: p for p in QIAN_DIAGONAL.parameters}
    given = {p.name: qian_options[p.name] for p in entry.parameters
             if p.stage == "extract" and p.name in qian_options and ours[p.name].same_as(p)}
    marginals = entry.extract(acq, fg, progress=progress, workers=workers, batch=batch, **entry.options(given))
    return extract_diagonal(acq, fg, marginals, max_candidates=max_candidates, max_boxes=max_boxes, cells=cells,
                            refit=refit, progress=progress, workers=workers, batch=batch)


QIAN_DIAGONAL = Method(
    name="qian-diagonal", paper="Qian, Gong & Yang's future work (ICCV 2015, Section 6): diagonal patterns (envmatte)",
    captures="qian's row/column backdrops plus cosine backdrops along the diagonals r + c (and/or r - c)",
    parameters=(K, SIGMA, O,
                CANDIDATES, Parameter("diagonals", "diag", "diagonal families: diag (r + c), anti (r - c) or both",
                                      "capture", check_axes),
                SOLVER, Parameter("threshold", 0.1, "Section 4.3.2's T for the row and column weights of a base "
                                  "that declares it, such as qian (low: a second region must survive it to be found)",
                                  check=check_fraction("threshold"), meaning=SECTION_T),
                LINES, SOLVER_OPTIONS, NOISE_MODEL,
                Parameter("max_candidates", 256, "candidate texels (rows x columns) per ambiguous pixel",
                          check=check_positive("max_candidates")),
                Parameter("max_boxes", 64, "texels kept per ambiguous pixel", check=check_positive("max_boxes")),
                Parameter("cells", CELLS, "segments per axis of each product's cells (1: products as they are)",
                          check=check_positive("cells")),
                Parameter("refit", "cells", "the ambiguous pixels: cells like the others, or texels (the first "
                          "version)", check=check_refit),
                # (qian-coherent: the configuration the docs measure below the separable oracle; qian is the cheaper
                # base, 4.7x faster and 1.556x the oracle on goblet-on-pan: docs/methods/qian-diagonal.md)
                Parameter("base", QIAN_COHERENT.name, "the method whose row and column weights it starts from "
                          "(any with marginals: qian-coherent, qian (cheaper), dft, or a plug-in)", check=check_base)),
    plan=diagonal_plan,
    needs=lambda acq: (check_families(acq, method="qian-diagonal"),
                       frame_profiles(acq.entries, int(acq.manifest["n"]), only=())),  # (the check alone)
    extract=_diagonal,
    assumes="qian's marginals; a pixel's transport is its product with weight moved between q x q cells "
            "(refit = texels: a pixel whose rows and columns both split, any non-negative texel set on their "
            "cross product)",
    load=load_kernels, panels=("two-region",))

METHODS = Registry("method", {m.name: m for m in (QIAN, QIAN_COHERENT, QIAN_DIAGONAL, DFT, DUAN, ZONGKER, GRAYCODE,
                                                   CHUANG, CHUANG_SINGLE, PEERS, WEXLER)},
                   group="envmatte.methods", kind=Method)


#: The method a command runs when none is named: the paper's.
DEFAULT_METHOD = QIAN.name


def get_method(name: str) -> Method:
    """Method entry by name (or ``module:ATTR`` / ``file.py:ATTR`` reference); an unknown name lists the known ones."""
    return METHODS.lookup(name)
