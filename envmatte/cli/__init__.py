"""The ``envmatte`` command line (a stable contract other tools call).

It sits on the roof: it imports every arrow (simulate, extract, evaluate),
and nothing imports it. Each module here registers its subcommands:
:mod:`.acquire` (``scenes``, ``methods``, ``simulate``), :mod:`.matte`
(``extract``, ``composite``), :mod:`.capture` (``backdrops``, ``import``), :mod:`.score` (``evaluate``, ``sweep``,
``report``). Bad input is one line on stderr naming the problem, exit code 2.
"""

from __future__ import annotations

import argparse
import sys

from envmatte.errors import EnvmatteError

from . import acquire, capture, matte, score


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="envmatte", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for module in (acquire, capture, matte, score):
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (EnvmatteError, FileExistsError, ValueError) as err:
        print(f"envmatte {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
