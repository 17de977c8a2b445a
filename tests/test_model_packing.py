"""phi0 from the design: de Larrard's compressible packing model against its closed-form
limits, and the packing index of the real FHWA mixes against their N = 0 readings."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from labtool.model import mix_inputs
from labtool.model import packing


def test_one_class_packs_at_beta_k_over_one_plus_k():
    # K = (1/beta)/(1/Phi - 1/beta)  =>  Phi = beta·K/(1 + K)
    assert_allclose(packing.packing_density([2.0], [1.0], k_index=9.0, beta=0.6), 0.6 * 9 / 10, rtol=1e-10)
    assert_allclose(packing.packing_density([2.0], [1.0], k_index=4.1, beta=0.55), 0.55 * 4.1 / 5.1, rtol=1e-10)


def test_identical_sizes_are_one_class():
    gamma = packing.virtual_packing([1.0, 1.0, 1.0], [0.2, 0.5, 0.3], 0.6)
    assert_allclose(gamma, 0.6, rtol=1e-12)


def test_binary_without_interaction_reaches_the_textbook_limits():
    """Sizes far apart: coarse-dominant gamma_1 = beta/(1 - y2) (fines fill the voids),
    fine-dominant gamma_2 = beta/(1 - (1 - beta)·y1) (coarse grains as inclusions)."""
    beta, y1 = 0.6, 0.7
    gamma = packing.virtual_packing([1.0, 1e-12], [y1, 1 - y1], beta)
    assert_allclose(gamma[0], beta / (1 - (1 - y1)), rtol=1e-5)
    assert_allclose(gamma[1], beta / (1 - (1 - beta) * y1), rtol=1e-5)
    # the actual packing lies below the virtual one and rises with the compaction index
    lo = packing.packing_density([1.0, 1e-12], [y1, 1 - y1], k_index=4.1)
    hi = packing.packing_density([1.0, 1e-12], [y1, 1 - y1], k_index=9.0)
    assert lo < hi < gamma.min()


def test_mixture_fraction_is_gmb_over_gmm():
    # aggregate filling 0.80 of the volume, Gsb 2.65, Pb 5 %: Gmb = 0.80·2.65/0.95
    assert_allclose(packing.mixture_fraction(0.80, 2.65, 2.45, 5.0), 0.80 * 2.65 / 0.95 / 2.45, rtol=1e-12)
    assert_allclose(packing.max_theoretical_gravity(2.65, 1.03, 5.0), 100 / (95 / 2.65 + 5 / 1.03), rtol=1e-12)


def test_fhwa_packing_index_orders_the_mixes_like_their_n0(store):
    """The real curves: the packing index ranks the three mixes as their measured N = 0 means
    do, and one coefficient carries it to their N = 0 means: each mix's ratio lies within 2 %
    of the three mixes' mean ratio (0.91 with the Gsb their JMF implies)."""
    from conftest import FHWA
    from labtool.store.imports import import_files
    from labtool.store.queries import load_curve, load_mix, specimen_rows

    import_files(store, [FHWA])
    index, n0 = {}, {}
    for m in ("20RAP", "40RAP-B", "40RAP-P"):
        index[m] = mix_inputs(load_mix(store, m)).packing_index
        n0[m] = np.mean([load_curve(store, r["id"]).phi_mix[0] for r in specimen_rows(store, m)])
    assert sorted(index, key=index.get) == sorted(n0, key=n0.get) == ["20RAP", "40RAP-B", "40RAP-P"]
    ratios = {m: n0[m] / index[m] for m in index}
    mean = np.mean(list(ratios.values()))
    for m, r in ratios.items():
        assert r == pytest.approx(mean, rel=0.02), m
