"""``envmatte extract`` and ``envmatte composite``: an acquisition into a matte, a matte in front of a picture."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from envmatte.extract.mask import MASK_THRESHOLD
from envmatte.extract.methods import DEFAULT_METHOD, get_method
from envmatte.extract.weights import PAPER_THRESHOLD


def _json(text: str, what: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        msg = f"{what}: not valid JSON ({err}): {text!r}"
        raise ValueError(msg) from None


def method_params(args) -> dict:
    """The method parameters the user gave (the method's defaults fill the rest, and it rejects the ones it lacks)."""
    given = {"solver": args.solver, "threshold": args.threshold, "max_lines": args.max_lines,
             "solver_options": _json(args.solver_options, "--solver-options") if args.solver_options else None}
    params = {k: v for k, v in given.items() if v is not None}
    if args.no_noise_model:
        params["noise_model"] = None
    elif args.noise_std is not None:
        params["noise_model"] = args.noise_std
    for item in args.param or []:
        name, sep, value = item.partition("=")
        if not sep or not name:
            msg = f"--param expects NAME=VALUE (VALUE as JSON, or plain text), got {item!r}"
            raise ValueError(msg)
        try:
            params[name.replace("-", "_")] = json.loads(value)
        except json.JSONDecodeError:
            params[name.replace("-", "_")] = value
    return params


def _extract(args) -> int:
    from envmatte.extract.pipeline import extract

    method = get_method(args.method)
    matte = extract(args.acquisition, method=args.method, mask=args.mask, mask_threshold=args.mask_threshold,
                    progress=not args.quiet, workers=args.workers, scheduler=args.scheduler, **method_params(args))
    matte.save(args.output, overwrite=args.overwrite)
    s = matte.meta["seconds"]
    low = float(matte.low_confidence.mean()) if matte.pixels.size else 0.0
    shown = [f"{p}={matte.meta[p]}" for p in ("solver", "k", "m") if p in matte.meta]
    print(f"wrote {args.output}: {matte.pixels.size} foreground px, method={method.name}"
          + "".join(f", {x}" for x in shown) + "; "
          f"{s['solve']:.2f} s solving ({matte.pixels.size / max(s['solve'], 1e-9):.0f} px/s), "
          + (f"{s['load']:.2f} s loading its compiled kernels, " if s.get("load", 0) >= 0.01 else "") +
          f"{low:.1%} low-confidence pixels")
    return 0


def _composite(args) -> int:
    from PIL import Image

    from envmatte.acquisition.preview import to_srgb8
    from envmatte.extract.background import background
    from envmatte.extract.matte import load_matte

    matte = load_matte(args.matte)
    bg = background(args.background, matte.n)
    out = matte.composite(bg)
    rgb = out if out.shape[2] == 3 else np.repeat(out.mean(axis=2, keepdims=True), 3, axis=2)
    # a temporary name, then a rename: a full disk never leaves a truncated PNG under the user's name
    path = Path(args.output)
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}")
    try:
        Image.fromarray(to_srgb8(rgb)).save(tmp, format="PNG")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    print(f"wrote {args.output} ({out.shape[1]}x{out.shape[0]})")
    return 0


def register(sub) -> None:
    p = sub.add_parser("extract", help="extract an environment matte from an acquisition")
    p.add_argument("acquisition", help="acquisition directory")
    p.add_argument("-o", "--output", required=True, help="matte to write (a .zarr directory)")
    p.add_argument("--method", default=DEFAULT_METHOD,
                   help="a method of envmatte methods, or module:ATTR / file.py:ATTR (default qian)")
    p.add_argument("--solver", help="solver of Eq. (3) for qian: dgs (default), fista, spgl1")
    p.add_argument("--threshold", type=float,
                   help=f"T of Section 4.3.2, relative to the largest line weight (default: the paper's {PAPER_THRESHOLD})")
    p.add_argument("--mask", choices=["stripes", "all"], default="stripes")
    p.add_argument("--mask-threshold", type=float, default=MASK_THRESHOLD)
    p.add_argument("--max-lines", type=int, help="rows/columns kept per pixel (default 64)")
    p.add_argument("--solver-options", help='JSON, e.g. \'{"K": 4}\' or \'{"lam": 0.02}\'')
    noise = p.add_mutually_exclusive_group()
    noise.add_argument("--no-noise-model", action="store_true",
                       help="no noise stop (the solver fits until the residual stops falling); by default the "
                            "camera's noise is estimated from the calibration frames and their references")
    noise.add_argument("--noise-std", type=float, metavar="SIGMA",
                       help="the camera's noise standard deviation (frame units), if you know it")
    p.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="any other parameter of the method (envmatte methods --long); repeatable")
    p.add_argument("--workers", type=int, help="cores to solve on (threads, or processes for solvers that hold "
                                              "the GIL; default: all)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="solve on a Dask cluster (tcp://HOST:8786), a task per pixel block; its workers must reach "
                        "the acquisition at the same path (docs/extraction.md#on-a-cluster)")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=_extract)

    p = sub.add_parser("composite", help="render a matte's object in front of a background image")
    p.add_argument("matte")
    p.add_argument("background", help="image file (PNG, JPEG, TIFF, ...) or checker:SIZE")
    p.add_argument("-o", "--output", required=True, help="PNG to write")
    p.set_defaults(func=_composite)
