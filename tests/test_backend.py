"""Variant choice: the scalar fallback renders the same images, and the tracer refuses it."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from envmatte.simulate.stats import mean_test
from tests.conftest import save_failure

#: Independent renders per variant (seeds 0..K-1): enough for Welch's t per pixel.
K = 8
SCRIPT = r"""
import json, sys
import numpy as np
from tests.conftest import tiny
from envmatte.simulate import backdrops, modes
from envmatte.simulate.backend import BackendError
s = tiny("sphere", res=12, n=16, spp=16)
mode = modes.DirectMode(s)
imgs = [mode.render(backdrops.checkerboard(16, 4), seed=seed).tolist() for seed in range(int(sys.argv[1]))]
try:
    modes.trace_channels(s)
    refused = ""
except BackendError as err:
    refused = str(err)
print(json.dumps({"images": imgs, "refused": refused}))
"""


def _run(variant):
    env = dict(os.environ, ENVMATTE_VARIANT=variant, PYTHONPATH=os.getcwd())
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(K)], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_scalar_fallback_direct_only():
    scalar, jit = _run("scalar_rgb"), _run("llvm_ad_mono")
    a, b = np.asarray(scalar["images"]), np.asarray(jit["images"])
    assert a.shape == b.shape and a.shape[0] == K
    # the same scene in both variants: every pixel agrees in expectation (Welch's t, Sidak-corrected)
    ok, p, thr = mean_test(a, b, alpha=0.01)
    if not ok:
        path = save_failure("scalar-vs-llvm", a.mean(0).squeeze(), b.mean(0).squeeze())
        pytest.fail(f"scalar_rgb and llvm_ad_mono differ (p = {p.min():.2g} < {thr:.2g}); see {path}")
    assert "JIT variant" in scalar["refused"]
    assert jit["refused"] == ""
