"""Benchmark: the compiled AdaDGS on pixel problems captured from a real extraction, replayed on one thread.

A kernel change is judged on the same problems before and after, with its result beside its time:
``--capture`` extracts ``qian`` from an acquisition on one thread and keeps the inputs of every fourth call
of :func:`extract.solvers.dgs_compiled.adadgs_pixels` (at the paper's scale, 7 batches of 26 031 pixel
problems); a replay times the kernel on them and prints its iterations, mean ``K`` and residual; with
``--save NAME`` it keeps the outputs, and with ``--against NAME`` compares its own to them (supports equal,
largest relative difference of ``X``, residual ratios). ``--floor`` also times DGS once at each problem's
chosen ``K`` and nothing else: the least any ``K`` schedule could do (issue 31). ``--levels`` times the
``K`` schedule's prefixes, so the cost of each level shows; ``--scan 0`` / ``--scan 1`` replays without /
with AdaDGS's ``scan_order`` whatever the capture ran with (problems captured before it existed ran
without). The replay is
deterministic, so alternating old and new code (``git stash``) and replaying each a few times separates a
change from the machine's drift. Kernel shares by function:
``perf record`` on a replay.

    .venv/bin/python benchmarks/paper_scale.py --keep /tmp/ps            # the paper-scale acquisition
    .venv/bin/python benchmarks/dgs_replay.py --capture /tmp/ps/qian --problems /tmp/cap.pkl
    .venv/bin/python benchmarks/dgs_replay.py --problems /tmp/cap.pkl --save base
    .venv/bin/python benchmarks/dgs_replay.py --problems /tmp/cap.pkl --against base   # after a change
"""

from __future__ import annotations

import argparse
import importlib
import pickle
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits


def capture(acq_path: str, problems: Path, every: int = 4) -> None:
    """Extract ``qian`` on one thread, keeping every ``every``-th batch's kernel inputs in ``problems``."""
    from envmatte.acquisition.store import open_acquisition
    from envmatte.extract.pipeline import extract
    from envmatte.extract.solvers import dgs_compiled

    dgs = importlib.import_module("envmatte.extract.solvers.dgs")  # the module, not the function it exports
    real, kept, calls = dgs_compiled.adadgs_pixels, [], [0]

    def spy(**kw):
        calls[0] += 1
        if calls[0] % every == 0:
            kept.append({k: np.array(v) if isinstance(v, np.ndarray) else v for k, v in kw.items()})
        return real(**kw)

    dgs.dgs_compiled.adadgs_pixels = spy
    try:
        extract(open_acquisition(acq_path), method="qian", progress=False, workers=1)
    finally:
        dgs.dgs_compiled.adadgs_pixels = real
    problems.write_bytes(pickle.dumps(kept))
    print(f"{len(kept)} of {calls[0]} batches, {sum(len(c['Aty']) for c in kept)} pixel problems -> {problems}")


def select(c: dict, sel) -> dict:
    """A captured batch's kernel arguments for its problems ``sel`` (a slice or indices): the per-problem
    arrays selected, the operator's as they are."""
    few = {k: (v[sel] if k in ("Aty", "yy", "y", "tol", "rows") else v) for k, v in c.items()}
    if "T" not in c:  # captured before the Gram tables: the dense Gram matrix's gathers
        few["T"], few["fr"] = np.zeros((2, 0)), np.zeros(0, np.int64)
    if c["allowed"].shape[0]:
        few["allowed"] = c["allowed"][sel]
    return few


def replay(batches: list[dict], schedule_steps: int | None = None, scan: bool | None = None) -> tuple[float, list]:
    """Seconds and outputs of the kernel on every batch (the first compiled beforehand on a few pixels);
    ``scan`` overrides the captured ``scan`` (problems captured before it existed ran without)."""
    from envmatte.extract.solvers import dgs_compiled

    def cut(c, rows):
        few = select(c, slice(None, rows))
        few["scan"] = bool(c.get("scan", False) if scan is None else scan)
        if schedule_steps is not None:
            few["schedule"] = c["schedule"][:schedule_steps]
        return few

    with threadpool_limits(1):
        dgs_compiled.adadgs_pixels(**cut(batches[0], 50))
        t0 = time.perf_counter()
        out = [dgs_compiled.adadgs_pixels(**cut(c, None)) for c in batches]
    return time.perf_counter() - t0, out


def floor(batches: list[dict], out: list) -> float:
    """Seconds of the least any AdaDGS schedule must do: DGS once at each problem's chosen ``K`` (the ``K`` of
    ``out``, a replay's outputs), cold, each ``K``'s problems in one call; no other step of the schedule."""
    from envmatte.extract.solvers import dgs_compiled

    seconds = 0.0
    with threadpool_limits(1):
        for c, o in zip(batches, out, strict=True):
            # a problem that ran but kept nothing (no step improved on zero) ran the schedule's first step
            used = np.where((o[3] == 0) & (o[2] > 0), c["schedule"][0], o[3])
            for K in np.unique(used[used > 0]):
                few = select(c, np.flatnonzero(used == K))
                few.update(scan=False, schedule=np.array([K], np.int64))
                t0 = time.perf_counter()
                dgs_compiled.adadgs_pixels(**few)
                seconds += time.perf_counter() - t0
    return seconds


def summary(seconds: float, out: list) -> str:
    iters, n = sum(int(o[2].sum()) for o in out), sum(len(o[1]) for o in out)
    K, res = np.concatenate([o[3] for o in out]), np.concatenate([o[1] for o in out])
    return f"{seconds:.2f} s, {iters} iterations ({iters / n:.2f} per problem), K mean {K.mean():.2f}, " \
           f"residual mean {res.mean():.5f}"


def compare(out: list, base: list) -> str:
    same = np.mean(np.concatenate([np.all((a[0] != 0) == (b[0] != 0), axis=1) for a, b in zip(out, base, strict=True)]))
    rel = np.concatenate([np.abs(a[0] - b[0]).max(1) / np.maximum(np.abs(b[0]).max(1), 1e-300)
                          for a, b in zip(out, base, strict=True)])
    res, rb = np.concatenate([o[1] for o in out]), np.concatenate([o[1] for o in base])
    q = res[rb > 0] / rb[rb > 0]
    return (f"same support on {same:.3%} of problems; relative X difference median {np.median(rel):.1e}, "
            f"largest {rel.max():.1e}; residual ratio mean {q.mean():.4f}, largest {q.max():.3f}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=Path, required=True, help="the captured problems (a pickle file)")
    ap.add_argument("--capture", metavar="ACQ", help="capture them from this acquisition first")
    ap.add_argument("--every", type=int, default=4, help="capture every EVERY-th batch (default 4)")
    ap.add_argument("--save", metavar="NAME", help="keep this replay's outputs as NAME (beside --problems)")
    ap.add_argument("--against", metavar="NAME", help="compare to the outputs kept as NAME")
    ap.add_argument("--levels", action="store_true", help="time each prefix of the K schedule")
    ap.add_argument("--floor", action="store_true",
                    help="also time DGS once at each problem's chosen K alone (the least any schedule does)")
    ap.add_argument("--scan", type=int, choices=(0, 1), default=None,
                    help="run with (1) or without (0) adadgs's scan order, whatever was captured")
    args = ap.parse_args(argv)
    if args.capture:
        capture(args.capture, args.problems, args.every)
    batches = pickle.loads(args.problems.read_bytes())
    if args.levels:
        schedule, before = batches[0]["schedule"], 0.0
        for steps in range(1, len(schedule) + 1):
            seconds, out = replay(batches, steps, args.scan)
            print(f"K up to {schedule[steps - 1]}: {summary(seconds, out)} (+{seconds - before:.2f} s)")
            before = seconds
        return
    seconds, out = replay(batches, scan=args.scan)
    print(summary(seconds, out))
    if args.floor:
        least = floor(batches, out)
        print(f"floor: {least:.2f} s, {least / seconds:.1%} of the replay (DGS once at each problem's chosen K)")
    kept = str(args.problems.with_name(f"{args.problems.stem}.{{}}.out.pkl"))
    if args.save:
        Path(kept.format(args.save)).write_bytes(pickle.dumps(out))
    if args.against:
        print(compare(out, pickle.loads(Path(kept.format(args.against)).read_bytes())))


if __name__ == "__main__":
    main()
