"""``envmatte backdrops`` and ``envmatte import``: a real monitor and camera in place of the simulator."""

from __future__ import annotations

import warnings

from envmatte.extract.methods import DEFAULT_METHOD, get_method

from .acquire import _gamma


def _backdrops(args) -> int:
    from tqdm import tqdm

    from envmatte.capture import slides

    method = get_method(args.method)
    params = {k: v for k, v in (("k", args.k), ("sigma", args.sigma)) if v is not None and k in method.names("capture")}
    plan = method.plan(args.n, args.seed, **method.capture_args(params))
    with tqdm(total=slides.slide_count(plan, args.n), desc="writing backdrops", unit="img", disable=args.quiet) as bar:
        out = slides.write_backdrops(args.output, method, n=args.n, seed=args.seed,
                                     display_gamma=_gamma(args.display_gamma), bits=args.bits, rate=args.rate,
                                     overwrite=args.overwrite, progress=bar.update, **params)
    m = slides.read_capture_manifest(out / "manifest.json")
    counts = {k: len(v) for k, v in m["passes"].items()}
    print(f"wrote {out}: {counts['object']} slides with the object ({len(m['frames'])} frames of {method.name}, "
          f"the grey ramp, checkerboards), {counts['reference']} without it; n={args.n}, {args.bits}-bit PNG"
          + (f", pre-compensated for display gamma {args.display_gamma}" if args.display_gamma else ""))
    seconds = (counts["object"] + 2) / args.rate
    print(f"  open {out / 'slideshow.html'} on the monitor: video mode takes {seconds:.0f} s per object pass at "
          f"{args.rate:g} slides/s (film at {3 * args.rate:g} fps); then `envmatte import` with {out / 'manifest.json'}")
    return 0


def _import(args) -> int:
    from envmatte.acquisition.store import open_acquisition
    from envmatte.capture.importer import import_capture

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = import_capture(args.photos, args.output, args.manifest, reference=args.reference, video=args.video,
                             reference_video=args.reference_video, stride=args.stride,
                             camera_gamma=_gamma(args.camera_gamma), black=args.black, channels=args.channels,
                             order_check=args.order_check, raw=args.raw, overwrite=args.overwrite)
    for w in caught:
        print(f"envmatte import: warning: {w.message}")
    a = open_acquisition(out)
    cam, cap = a.manifest["camera"], a.manifest["capture"]
    for what, c in cap["order_check"].items():
        if c["decision"] == "confirmed":
            print(f"  {what} pass: order confirmed on {c['pixels']} decoded pixels ({c['told_apart']} of {c['photos']} "
                  f"photos told apart from every other slide; stripe levels resolved: row {c['stripes']['row']['resolved']}"
                  f"/{c['stripes']['row']['levels']}, column {c['stripes']['col']['resolved']}/{c['stripes']['col']['levels']})")
    white = cap["white"]
    print(f"  units: divided by each pixel's white (median {white['median']:.3g} of full scale; {white['source']})")
    print(f"wrote {out}: {len(a.entries)} frames, {a.shape[1]}x{a.shape[0]} px, channels {', '.join(a.manifest['channels'])}; "
          f"camera gamma {cam['gamma']:.3g} ({cam['source']}); "
          + ("reference frames for the mask" if a.reference is not None else "no reference pass: extract with --mask all"))
    return 0


def register(sub) -> None:
    p = sub.add_parser("backdrops", help="write a method's backdrops as image files and a slideshow for a real monitor")
    p.add_argument("-o", "--output", required=True, help="folder to write (manifest.json, slideshow.html, images)")
    p.add_argument("--method", default=DEFAULT_METHOD, help=f"whose backdrops (envmatte methods; default {DEFAULT_METHOD})")
    p.add_argument("--n", type=int, default=1024, help="backdrop resolution: monitor pixels per side (default 1024)")
    p.add_argument("--k", type=int, help="phase regions (methods that take it)")
    p.add_argument("--sigma", type=float, help="measurement cost m / 2n (methods that take it)")
    p.add_argument("--display-gamma", help="pre-compensate for this display gamma (a number or 'srgb')")
    p.add_argument("--bits", type=int, default=8, choices=(8, 16), help="PNG bit depth")
    p.add_argument("--rate", type=float, default=2.0, help="slides per second in video mode (default 2, the paper's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=_backdrops)

    p = sub.add_parser("import", help="build an acquisition from photographs or a video of the backdrops")
    p.add_argument("photos", nargs="?", help="folder of the object pass's photographs (or give --video)")
    p.add_argument("-o", "--output", required=True, help="acquisition directory to write")
    p.add_argument("--manifest", required=True, help="the capture's manifest.json (from envmatte backdrops)")
    p.add_argument("--reference", help="folder of the reference pass's photographs (object removed)")
    p.add_argument("--video", help="the object pass filmed in video mode")
    p.add_argument("--reference-video", help="the reference pass filmed in video mode")
    p.add_argument("--stride", type=int, help="camera frames per slide in a video (default 3)")
    p.add_argument("--camera-gamma", help="the camera's transfer function (a number or 'srgb'; default: from the "
                                          "grey ramp if the backdrops were pre-compensated, else linear)")
    p.add_argument("--black", help="a dark frame (lens capped) to subtract")
    p.add_argument("--order-check", default="strict", choices=("strict", "warn", "off"),
                   help="photos found out of place: stop (strict, default), warn and import as given, or no check")
    p.add_argument("--channels", choices=("auto", "mono", "rgb"), default="auto")
    p.add_argument("--raw", default="half", choices=("half", "demosaic"),
                   help="RAW photos (DNG, CR2, NEF, ARW, ...): each 2 x 2 cell of the colour mosaic one pixel "
                        "(exact, half resolution; default) or LibRaw's interpolation (full resolution)")
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(func=_import)
