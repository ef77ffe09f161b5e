"""Deterministic sub-seeds: one user seed, independent streams per purpose."""

from __future__ import annotations

import zlib

import numpy as np


def derive(seed: int, *parts) -> int:
    """A 32-bit seed for ``parts`` (strings or ints) derived from ``seed``.

    Different ``parts`` give statistically independent streams, so e.g. the two
    ground-truth renders used for the noise floor never share samples.
    """
    words = [int(seed)] + [zlib.crc32(p.encode()) if isinstance(p, str) else int(p) for p in parts]
    return int(np.random.SeedSequence(words).generate_state(1)[0])
