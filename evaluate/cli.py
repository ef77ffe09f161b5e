"""``envmatte evaluate MATTE ACQ [--json]`` (registered by :mod:`simulate.cli`)."""

from __future__ import annotations

import json
import math


def _evaluate(args) -> int:
    from extract.matte import load_matte

    from .metrics import evaluate

    metrics = evaluate(load_matte(args.matte), args.acquisition, oracle=not args.no_oracle)
    if args.json:
        print(json.dumps(metrics))
        return 0
    width = max(map(len, metrics))
    for key, value in metrics.items():
        if isinstance(value, float):
            text = f"{value:.6g}" if math.isfinite(value) else str(value)
        elif isinstance(value, list):
            text = ", ".join(f"{v:.6g}" for v in value)
        else:
            text = str(value)
        print(f"{key:<{width}}  {text}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("evaluate", help="score a matte against its simulated acquisition's ground truth")
    p.add_argument("matte")
    p.add_argument("acquisition")
    p.add_argument("--json", action="store_true", help="one JSON object")
    p.add_argument("--no-oracle", action="store_true", help="skip the separable-oracle floors")
    p.set_defaults(func=_evaluate)
