"""Variant choice: the scalar fallback renders the same images, and the tracer refuses it."""

import json
import os
import subprocess
import sys

SCRIPT = r"""
import json, sys
import numpy as np
from tests.conftest import tiny
from envmatte.simulate import backdrops, modes
from envmatte.simulate.backend import BackendError
s = tiny("sphere", res=12, n=16, spp=64)
img = modes.DirectMode(s).render(backdrops.checkerboard(16, 4), seed=0)
try:
    modes.trace_channels(s)
    refused = ""
except BackendError as err:
    refused = str(err)
print(json.dumps({"mean": float(img.mean()), "refused": refused}))
"""


def _run(variant):
    env = dict(os.environ, ENVMATTE_VARIANT=variant, PYTHONPATH=os.getcwd())
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_scalar_fallback_direct_only():
    scalar, jit = _run("scalar_rgb"), _run("llvm_ad_mono")
    # the same scene in both variants: image means agree to Monte Carlo accuracy
    assert abs(scalar["mean"] - jit["mean"]) < 0.02
    assert "JIT variant" in scalar["refused"]
    assert jit["refused"] == ""
