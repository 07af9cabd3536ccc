"""The causal line fit of body-part tracks against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from dsec_replay.tracks import causal_linear_fit


def test_a_straight_line_is_reproduced_exactly_without_lag() -> None:
    t = np.arange(200) * 0.002
    line = np.stack([0.3 * t + 1.0, -0.2 * t, np.full_like(t, 0.9)], axis=1)
    assert causal_linear_fit(line, t, 0.2) == pytest.approx(line, abs=1e-12)


def test_it_never_looks_into_the_future() -> None:
    t = np.arange(300) * 0.002
    x = np.zeros((300, 3))
    x[200:, 0] = 0.05  # the part is pushed away at t = 0.4 s
    out = causal_linear_fit(x, t, 0.2)
    assert np.all(out[:200] == 0.0)  # before the push nothing moves
    centred = np.convolve(np.pad(x[:, 0], 50, mode="edge"), np.ones(101) / 101, mode="valid")
    assert centred[195] > 0.0  # a centred average would already show the push


def test_noise_is_reduced_on_a_still_part() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(2000) * 0.002
    x = rng.normal(0.0, 0.005, size=(2000, 3))
    out = causal_linear_fit(x, t, 0.2)
    assert np.std(out[200:]) < 0.4 * np.std(x)  # 100-sample line fit: sigma ~ 2/sqrt(100) of the raw
