"""The robust linear least squares of the outliers' fit against scipy's TRF (the independent answer)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares  # the independent answer

from calib.identification.solver import _robust_cost, robust_linear


@pytest.mark.parametrize("loss", ["soft_l1", "huber"])
@pytest.mark.parametrize("seed", [0, 1])
def test_robust_linear_matches_scipy_trf(loss, seed):
    """A linear model of 400 rows and 12 unknowns of mixed scales, 20 um noise and 10 % gross
    outliers (5 mm): the same minimiser as scipy's TRF with the same loss, and the outliers do not
    pull it (the plain least squares is far off)."""
    rng = np.random.default_rng(seed)
    scale = np.where(np.arange(12) % 2, 1.0, 1.0 / 0.8)
    J = rng.standard_normal((400, 12)) * scale
    d_true = 1e-3 * rng.standard_normal(12) / scale
    r = -J @ d_true + 20e-6 * rng.standard_normal(400)
    bad = rng.choice(400, 40, replace=False)
    r[bad] += 5e-3 * rng.choice([-1.0, 1.0], 40)
    f = 40e-6
    d = robust_linear(r, J, loss, f, 1.0 / scale)
    ref = least_squares(lambda x: r + J @ x, np.zeros(12), jac=lambda x: J, method="trf", tr_solver="exact",
                        loss=loss, f_scale=f, x_scale=1.0 / scale, ftol=1e-15, xtol=1e-15, gtol=1e-15)
    assert _robust_cost(r + J @ d, loss, f) == pytest.approx(2 * ref.cost, rel=1e-9)
    np.testing.assert_allclose(d, ref.x, rtol=0, atol=1e-9)
    plain = np.linalg.lstsq(J, -r, rcond=None)[0]
    assert np.abs(d - d_true).max() < 0.2 * np.abs(plain - d_true).max()
