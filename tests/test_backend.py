"""Variant choice: the scalar fallback renders the same images, and the tracer refuses it."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from envmatte.acquisition import backdrops
from envmatte.simulate.stats import mean_test
from tests.conftest import save_failure

#: Independent renders per variant (seeds 0..K-1): enough for Welch's t per pixel.
K = 8
SCRIPT = r"""
import json, sys
import numpy as np
from tests.conftest import tiny
from envmatte.acquisition import backdrops
from envmatte.simulate import modes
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


@pytest.mark.parametrize("name", ["sphere", "trophy"])
def test_packed_renders_are_each_backdrops_own_render(name):
    # the ground truth renders backdrops three to an rgb render (simulate.backend.packed_variant): with grey
    # materials and no Russian roulette the paths do not depend on the radiance, so each channel must be the
    # mono render of its backdrop with the same seed, to float rounding (measured 6e-8 on the 256 x 256 goblet);
    # a swapped channel, a flipped texture or a different sample stream would differ by the image's contrast.
    # The trophy is dispersive, three channels of several wavelength bins each.
    from envmatte.simulate import modes
    from tests.conftest import tiny

    s = tiny(name, res=16, n=16, spp=8)
    mode = modes.DirectMode(s, devices=False)
    rng = np.random.default_rng(3)
    images = [backdrops.checkerboard(16, 2), backdrops.checkerboard(16, 4), rng.random((16, 16)), rng.random((16, 16))]
    updates = []
    shared = mode.render_shared(images, seed=11, progress=updates.append)
    assert shared.shape == (16, 16, len(mode.weights), 4)
    assert updates == [3, 1]  # one packed render of three, one mono render of the fourth
    for j, img in enumerate(images):
        np.testing.assert_allclose(shared[..., j], mode.render(img, seed=11), atol=2e-6)
    # a different seed is a different sample stream: the test above can fail
    assert np.abs(mode.render_shared(images[:1], seed=12)[..., 0] - shared[..., 0]).max() > 1e-3
