"""kernels/rng.py: counter-based streams, bit-exact against the NumPy PCG reference, and well mixed."""

from __future__ import annotations

import numpy as np
import warp as wp

import kernel_refs as ref
from magslam_warp.kernels.rng import stream

DRAWS = 4


@wp.kernel(enable_backward=False)
def draw_kernel(seed: wp.array(dtype=wp.int32), entry: wp.array(dtype=wp.int32),
                purpose: wp.array(dtype=wp.int32), index: wp.array(dtype=wp.int32),
                out: wp.array2d(dtype=wp.float32)):
    i = wp.tid()
    state = stream(seed[i], entry[i], purpose[i], index[i])
    for k in range(DRAWS):
        out[i, k] = wp.randf(state)


def draw(seed, entry, purpose, index, device) -> np.ndarray:
    seed, entry, purpose, index = np.broadcast_arrays(*(np.asarray(a, np.int32) for a in (seed, entry, purpose, index)))
    n = seed.size
    out = wp.zeros((n, DRAWS), dtype=wp.float32, device=device)
    wp.launch(draw_kernel, dim=n, device=device,
              inputs=[wp.array(seed.ravel(), dtype=wp.int32, device=device),
                      wp.array(entry.ravel(), dtype=wp.int32, device=device),
                      wp.array(purpose.ravel(), dtype=wp.int32, device=device),
                      wp.array(index.ravel(), dtype=wp.int32, device=device), out])
    return out.numpy()


def test_streams_match_the_numpy_pcg_reference_bit_for_bit(device):
    rng = np.random.default_rng(1)
    n = 4000
    seed = np.concatenate([[0, 1, 2**31 - 1, 7], rng.integers(0, 2**31, n - 4)])
    entry = rng.integers(0, 100_000, n)
    purpose = rng.integers(1, 4, n)
    index = rng.integers(0, 1_000_000, n)
    got = draw(seed, entry, purpose, index, device)
    want = ref.uniforms(seed, entry, purpose, index, DRAWS)
    assert np.array_equal(got.astype(np.float64), want)
    assert got.min() >= 0.0 and got.max() < 1.0


def test_same_inputs_give_the_same_numbers_and_any_changed_input_others():
    base = dict(seed=11, entry=5, purpose=1, index=3)
    a = draw(**base, device="cpu")
    assert np.array_equal(a, draw(**base, device="cpu"))
    for name, value in (("seed", 12), ("entry", 6), ("purpose", 2), ("index", 4)):
        assert not np.array_equal(a, draw(**{**base, name: value}, device="cpu")), name


def test_first_draws_over_particles_are_uniform():
    """Chi-square over 64 bins and KS, both at alpha = 1e-3, of the first draw of 65,536 particle streams."""
    n = 65_536
    u = draw(3, 17, 1, np.arange(n), "cpu")[:, 0]
    counts = np.bincount((u * 64).astype(int), minlength=64)
    chi2 = float(np.sum((counts - n / 64) ** 2 / (n / 64)))
    assert ref.chi2_lower(63, 1e-3) < chi2 < ref.chi2_upper(63, 1e-3)
    assert ref.ks_uniform(u, 0.0, 1.0) < ref.ks_critical(n, 1e-3)


def test_neighbouring_streams_and_successive_draws_are_uncorrelated():
    """|Pearson r| < 4.5 / sqrt(n) (about alpha = 1e-5 each) between streams one counter apart."""
    n = 32_768
    idx = np.arange(n)
    base = draw(5, 40, 1, idx, "cpu")
    limit = 4.5 / np.sqrt(n)
    others = {"next seed": draw(6, 40, 1, idx, "cpu")[:, 0], "next entry": draw(5, 41, 1, idx, "cpu")[:, 0],
              "next purpose": draw(5, 40, 2, idx, "cpu")[:, 0], "next index": np.roll(base[:, 0], -1),
              "second draw": base[:, 1]}
    for name, other in others.items():
        r = np.corrcoef(base[:, 0], other)[0, 1]
        assert abs(r) < limit, (name, r)
    # the pair (first, second draw) fills the unit square evenly: 8 x 8 cells, chi-square alpha = 1e-3
    cells = np.bincount((base[:, 0] * 8).astype(int) * 8 + (base[:, 1] * 8).astype(int), minlength=64)
    chi2 = float(np.sum((cells - n / 64) ** 2 / (n / 64)))
    assert chi2 < ref.chi2_upper(63, 1e-3)


GOLDEN = [  # (seed, entry, purpose, index) -> first draw, recorded from the kernel before the uint32-constant fix
    ((0, 0, 1, 0), 0.5292696356773376), ((0, 1, 2, 1), 0.4622495770454407), ((0, 5, 1, 999), 0.5707870721817017),
    ((12345, 2, 3, 2), 0.5390810370445251), ((2**31 - 1, 0, 1, 0), 0.832491397857666),
    ((2**31 - 1, 5, 1, 999), 0.20178616046905518),
]


def test_golden_first_draws_are_unchanged(device):
    """Seeded golden values: results recorded before the PCG constants became typed uint32 constants
    (the stream must not change, or every seeded run in the repository would change with it)."""
    keys = np.array([k for k, _ in GOLDEN])
    got = draw(keys[:, 0], keys[:, 1], keys[:, 2], keys[:, 3], device)[:, 0]
    np.testing.assert_array_equal(got, np.array([v for _, v in GOLDEN], np.float32))
