"""The ``envmatte`` command line (a stable contract other tools call).

Subcommands are registered by each package's ``cli.register(subparsers)``:
``simulate`` owns ``scenes`` and ``simulate``; ``extract`` and ``evaluate``
add theirs when present.
"""

from __future__ import annotations

import argparse
import importlib
import sys


def _scenes(args) -> int:
    from .scene import list_scenes

    scenes = list_scenes()
    width = max(map(len, scenes), default=0)
    for name, desc in scenes.items():
        print(f"{name:<{width}}  {desc}")
    return 0


def _simulate(args) -> int:
    from .pipeline import simulate
    from .scene import load_scene

    scene = load_scene(args.scene).override(
        k=args.k, sigma=args.sigma, resolution=args.resolution, backdrop_res=args.backdrop_res,
        spp=args.spp, seed=args.seed, max_depth=args.max_depth, truth_spp=args.truth_spp,
        noise=args.noise, gamma=_gamma(args.gamma), precompensate=args.precompensate or None,
        dispersion=False if args.no_dispersion else None, channels="mono" if args.mono else None)
    out = simulate(scene, args.output, mode=args.mode, overwrite=args.overwrite, progress=not args.quiet)
    from .acquisition import open_acquisition

    a = open_acquisition(out)
    p = a.manifest["plan"]
    t = a.manifest["truth"]
    print(f"wrote {out}: {len(a.entries)} frames ({p['m']} frequency frames, k={p['k']}, "
          f"sigma={p['sigma']:.4g}, N={p['N']}, M={p['M']}), {a.shape[1]}x{a.shape[0]} px, n={p['n']}")
    cut = t["cutoff"]
    print(f"  object mask: {t['mask_pixels']} px; Monte Carlo noise floor (MSE) {t['noise_floor_mse'][0]:.3g}")
    print(f"  paths cut at max_depth={cut['max_depth']}: {cut['mean_fraction']:.2%} of samples, "
          f"{cut['mask_mean_energy']:.3%} of the object's light (worst pixel: {cut['max_fraction']:.1%} of its samples)")
    if "colour" in t:
        print(f"  colour ground truth: {', '.join(b['name'] for b in t['colour']['backdrops'])} "
              f"({len(a.manifest['channels'])} channels: {', '.join(a.manifest['channels'])})")
    print(f"  preview: {out / 'preview.png'}")
    return 0


def _gamma(text):
    if text is None or text == "srgb":
        return text
    try:
        return float(text)
    except ValueError:
        msg = f"--gamma must be a number or 'srgb', got {text!r}"
        raise ValueError(msg) from None


def register(sub) -> None:
    p = sub.add_parser("scenes", help="list the built-in scenes")
    p.set_defaults(func=_scenes)
    p = sub.add_parser("simulate", help="simulate an acquisition of a scene")
    p.add_argument("scene", help="built-in scene name or path to a scene .toml file")
    p.add_argument("-o", "--output", required=True, help="acquisition directory to write")
    p.add_argument("--k", type=int, help="phase regions (1 or even)")
    p.add_argument("--sigma", type=float, help="measurement cost m / 2n")
    p.add_argument("--mode", choices=["transport", "direct"], default="transport")
    p.add_argument("--resolution", type=int, help="image width in pixels (height keeps the aspect)")
    p.add_argument("--backdrop-res", type=int, help="backdrop resolution n (monitor pixels per side)")
    p.add_argument("--spp", type=int, help="samples per pixel")
    p.add_argument("--truth-spp", type=int, help="samples per pixel of the ground-truth checkerboard renders")
    p.add_argument("--max-depth", type=int, help="object interactions followed per path")
    p.add_argument("--seed", type=int)
    p.add_argument("--noise", type=float, help="camera shot-noise std at full-scale intensity (e.g. 0.01)")
    p.add_argument("--gamma", help="display gamma (a number or 'srgb'); patterns shown as they are")
    p.add_argument("--precompensate", action="store_true", help="pre-compensate the patterns for the display gamma")
    p.add_argument("--no-dispersion", action="store_true", help="every dispersive glass at its fixed IOR n_d")
    p.add_argument("--mono", action="store_true", help="one monochrome channel of white patterns")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output directory")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_simulate)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="envmatte", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub)
    for pkg in ("extract", "evaluate"):
        try:
            mod = importlib.import_module(f"{pkg}.cli")
        except ModuleNotFoundError:
            continue
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from .acquisition import AcquisitionError
    from .backend import BackendError
    try:
        from extract.matte import MatteError
    except ModuleNotFoundError:  # extract not installed
        MatteError = AcquisitionError  # noqa: N806
    from .meshes import MeshError
    from .scene import SceneError

    try:
        return args.func(args)
    except (SceneError, MeshError, AcquisitionError, MatteError, BackendError, FileExistsError, ValueError) as err:
        print(f"envmatte {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
