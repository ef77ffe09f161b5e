"""``envmatte extract`` and ``envmatte composite`` (registered by :mod:`simulate.cli`)."""

from __future__ import annotations

import json

import numpy as np


def _extract(args) -> int:
    from .pipeline import extract

    opts = json.loads(args.solver_options) if args.solver_options else None
    matte = extract(args.acquisition, method=args.method, solver=args.solver, threshold=args.threshold,
                    mask=args.mask, mask_threshold=args.mask_threshold, max_lines=args.max_lines,
                    progress=not args.quiet, solver_options=opts, noise=None if args.no_noise_model else "auto")
    matte.save(args.output, overwrite=args.overwrite)
    s = matte.meta["seconds"]
    low = float(matte.low_confidence.mean()) if matte.pixels.size else 0.0
    print(f"wrote {args.output}: {matte.pixels.size} foreground px, method={args.method}"
          + (f"/{args.solver}" if args.method == "qian" else "")
          + f", k={matte.meta['k']}, m={matte.meta['m']} frequency frames; "
          f"{s['solve']:.2f} s solving ({matte.pixels.size / max(s['solve'], 1e-9):.0f} px/s), "
          f"{low:.1%} low-confidence pixels")
    return 0


def read_image(path) -> np.ndarray:
    """A background image as linear float intensities in [0, 1] (8-bit files are sRGB-decoded)."""
    from PIL import Image

    from simulate.acquisition import AcquisitionError

    try:
        img = Image.open(path)
        img.load()
    except (OSError, ValueError) as err:
        msg = f"cannot read background image {path}: {err}"
        raise AcquisitionError(msg) from err
    a = np.asarray(img.convert("RGB") if img.mode not in ("L", "I;16", "I", "F") else img, dtype=np.float64)
    if img.mode in ("L", "RGB", "RGBA", "P"):
        import colour

        a = colour.cctf_decoding(a / 255.0, function="sRGB")
    elif img.mode.startswith("I;16") or img.mode == "I":
        a = a / 65535.0
    return a


def background(spec: str, n: int) -> np.ndarray:
    """``checker:SIZE`` (a checkerboard of SIZE-pixel squares on the matte's monitor) or an image file."""
    if spec.startswith("checker:"):
        from simulate.backdrops import checkerboard

        try:
            size = int(spec.split(":", 1)[1])
        except ValueError:
            msg = f"background {spec!r}: expected checker:SIZE with an integer SIZE"
            raise ValueError(msg) from None
        return checkerboard(n, size)
    return read_image(spec)


def _composite(args) -> int:
    from PIL import Image

    from simulate.preview import to_srgb8

    from .matte import load_matte

    matte = load_matte(args.matte)
    bg = background(args.background, matte.n)
    out = matte.composite(bg)
    rgb = out if out.shape[2] == 3 else np.repeat(out.mean(axis=2, keepdims=True), 3, axis=2)
    Image.fromarray(to_srgb8(rgb)).save(args.output)
    print(f"wrote {args.output} ({out.shape[1]}x{out.shape[0]})")
    return 0


def register(sub) -> None:
    from .mask import MASK_THRESHOLD
    from .methods import METHODS
    from .pipeline import MAX_LINES
    from .solvers import SOLVERS
    from .weights import PAPER_THRESHOLD

    p = sub.add_parser("extract", help="extract an environment matte from an acquisition")
    p.add_argument("acquisition", help="acquisition directory")
    p.add_argument("-o", "--output", required=True, help="matte to write (a .zarr directory)")
    p.add_argument("--method", choices=sorted(METHODS), default="qian")
    p.add_argument("--solver", choices=sorted(SOLVERS), default="dgs")
    p.add_argument("--threshold", type=float, default=PAPER_THRESHOLD,
                   help="T of Section 4.3.2, relative to the largest line weight (default: the paper's 0.5)")
    p.add_argument("--mask", choices=["stripes", "all"], default="stripes")
    p.add_argument("--mask-threshold", type=float, default=MASK_THRESHOLD)
    p.add_argument("--max-lines", type=int, default=MAX_LINES, help="rows/columns kept per pixel")
    p.add_argument("--solver-options", help='JSON, e.g. \'{"K": 4}\' or \'{"lam": 0.02}\'')
    p.add_argument("--no-noise-model", action="store_true",
                   help="ignore the manifest's camera noise model (DGS then fits until the residual stops falling)")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=_extract)

    p = sub.add_parser("composite", help="render a matte's object in front of a background image")
    p.add_argument("matte")
    p.add_argument("background", help="image file (PNG, JPEG, TIFF, ...) or checker:SIZE")
    p.add_argument("-o", "--output", required=True, help="PNG to write")
    p.set_defaults(func=_composite)
