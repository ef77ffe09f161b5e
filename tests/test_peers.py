"""Peers & Dutre's adaptive wavelets: the simulator answers each round, the model's own transports come back exactly."""

import numpy as np
import pytest
import scipy.sparse as sp

from envmatte.acquisition import plan
from envmatte.acquisition.store import open_acquisition
from envmatte.errors import AcquisitionError
from envmatte.evaluate.metrics import composite_errors
from envmatte.evaluate.oracle import block_oracle_matte
from envmatte.extract.methods import get_method
from envmatte.extract.peers import refine
from envmatte.extract.pipeline import extract
from envmatte.simulate.adaptive import capture

from .conftest import composed_acquisition, tiny


def test_its_own_model_is_recovered_round_by_round(tmp_path, rng):
    # each pixel's light evenly on 1-3 cells of the 8 x 8 grid (level 3), all in the monitor's top-left quarter:
    # wavelets down to level 2 resolve it exactly; the refinement must follow the light and skip the rest
    # (3 level-0 wavelets, the 4 level-1 cells' 12, then only the top-left cell's 4 children: 12 more)
    n, P, cells = 32, 30, 4
    T = np.zeros((P, n, n))
    used = set()
    for i in range(P):
        for _ in range(rng.integers(1, 4)):
            r, c = rng.integers(0, cells, 2)
            used.add((int(r), int(c)))
            T[i, r * 4:(r + 1) * 4, c * 4:(c + 1) * 4] += rng.uniform(0.3, 1.0) / 16
    T /= T.sum(axis=(1, 2), keepdims=True)
    rho = rng.uniform(0.4, 0.9, P)
    T = sp.csr_matrix(T.reshape(P, -1) * rho[:, None])
    first = plan.make_haar_plan(n, threshold=0.02, max_level=2)
    entries = first.frames
    for r in range(5):  # the feedback loop, with an exact camera
        path = composed_acquisition(tmp_path / f"round{r}", entries, n, T, np.full(P, 0.02), plan=first.params())
        more = refine(open_acquisition(path))
        if not more:
            break
        entries = entries + more
    assert r == 2  # rounds for levels 1 and 2, then nothing more to ask
    haar = [e for e in entries if e["family"] == "haar"]
    assert len(haar) == 3 + 12 + 12  # of the full basis's 63
    m = extract(path, method="peers", mask="all", progress=False)
    B = rng.uniform(size=(n, n))
    np.testing.assert_allclose(m.composite(B).reshape(-1), 0.02 + T @ B.ravel(), atol=1e-5)
    assert m.meta["m"] == len(haar) and m.meta["levels"] == 3


def test_an_acquisition_grows_from_its_transport(tmp_path):
    from envmatte.simulate.extend import extend
    from envmatte.simulate.pipeline import simulate

    scene = tiny("sphere", res=16, n=16, spp=8, truth_spp=2)
    first = plan.make_haar_plan(16, max_level=2)
    more = [{"family": "haar", "level": 1, "row": 1, "col": 0, "kind": k} for k in ("h", "v", "d")]
    grown = extend(scene, simulate(scene, tmp_path / "a", progress=False, plan=first), more, stream="round-1")
    both = plan.PatternPlan(first.frames + more, "haar", first.settings)
    whole = simulate(scene, tmp_path / "b", progress=False, plan=both)
    a, b = open_acquisition(grown), open_acquisition(whole)
    assert a.entries == b.entries
    np.testing.assert_allclose(a.frames[:], b.frames[:], atol=1e-6)  # an ideal camera: the same frames
    direct = simulate(scene, tmp_path / "c", mode="direct", progress=False, plan=first)
    with pytest.raises(AcquisitionError, match="only a transport-mode simulation"):
        extend(scene, direct, more, stream="round-1")


@pytest.mark.parametrize("name,ratio", [("sphere", 1.05), ("goblet-on-pan", 1.5)])
def test_scenes_come_near_their_cell_ceiling(tmp_path, name, ratio):
    # 48 px, n = 64, wavelets to level 4 (leaves of 2 texels): against the block oracle on that 32 x 32 grid,
    # measured 1.00 (sphere: every cell refined, 1023 wavelets) and 1.32 (goblet-on-pan: 999)
    scene = tiny(name, res=48, n=64, spp=16, truth_spp=32)
    m = get_method("peers")
    a = open_acquisition(capture(scene, tmp_path / name, m.make_plan(64, 0, max_level=4), method=m.name,
                                 refine=m.refine, progress=False))
    mask = a.truth["mask"][:]
    mse = float(np.mean(composite_errors(extract(a, method="peers", progress=False), a, mask)))
    ceiling = float(np.mean(composite_errors(block_oracle_matte(a, 32), a, mask)))
    assert 0.95 * ceiling < mse < ratio * ceiling, (mse, ceiling)
