"""Weights normalised per batch: a row's share of the fit against its share of the weight."""

import numpy as np
import pytest

from otpipe.agents import weighting


def test_equal_weights_give_every_row_the_same_share_and_whole_batches():
    out = weighting.batch_normalised(np.full(200, 3.0), batch_size=16)
    np.testing.assert_allclose(out["shares"], 1 / 200)
    assert out["batch_effective_fraction"] == pytest.approx(1.0)


def test_a_row_that_outweighs_the_rest_carries_its_own_batches_not_the_whole_fit():
    n, batch = 1000, 10
    w = np.ones(n)
    w[0] = 1e6
    assert weighting.spread(w)["effective_fraction"] == pytest.approx(1 / n, rel=0.01)  # over the union: one row
    out = weighting.batch_normalised(w, batch_size=batch)
    # Drawn into a batch with probability about batch / n, it then carries almost all of it.
    assert out["shares"][0] == pytest.approx(batch / n, rel=0.05)
    assert weighting.spread(out["shares"])["effective_fraction"] == pytest.approx(
        1 / (n * (0.01**2 + 0.99**2 / (n - 1))), rel=0.02
    )
    assert out["batch_effective_fraction"] == pytest.approx(1.0)  # the median batch lacks it


def test_shares_match_the_fit_of_simulated_batches():
    rng = np.random.default_rng(3)
    w = np.exp(rng.normal(0.0, 2.0, 300))  # heavy-tailed, like exp(advantage)
    batch, draws = 8, 200_000
    idx = rng.integers(0, w.size, (draws, batch))
    simulated = np.zeros(w.size)
    np.add.at(simulated, idx, w[idx] / w[idx].sum(1, keepdims=True))
    simulated /= simulated.sum()
    shares = weighting.batch_normalised(w, batch_size=batch, batches=20_000)["shares"]
    heavy = np.argsort(-w)[:30]  # the rows whose share the normalisation cuts most
    np.testing.assert_allclose(shares[heavy], simulated[heavy], rtol=0.1)
    assert shares[heavy].sum() < (w[heavy] / w.sum()).sum() * 0.8


def test_rows_whose_weight_underflowed_to_zero_get_no_share_and_no_weights_are_refused():
    out = weighting.batch_normalised(np.array([1.0, 0.0, 1.0, 0.0]), batch_size=2)
    np.testing.assert_allclose(out["shares"], [0.5, 0.0, 0.5, 0.0])
    for bad in (np.zeros(3), np.array([1.0, np.nan]), np.array([1.0, -1.0])):
        with pytest.raises(ValueError, match="non-negative, and one of them positive"):
            weighting.batch_normalised(bad, batch_size=2)
