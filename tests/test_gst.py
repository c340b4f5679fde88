import numpy as np
import pytest
import torch

from ggconv.nn.functional import gst, gst_threshold


def _brute_force(z, beta, p):
    grid = np.linspace(-4, 4, 800001)  # step 1e-5
    penalty = beta * np.abs(grid) ** p
    argmin, best = np.empty(len(z)), np.empty(len(z))
    for i, zi in enumerate(z):  # one row at a time: a 241 x 800001 matrix would not fit in cache
        h = 0.5 * (grid - zi) ** 2 + penalty
        k = h.argmin()
        argmin[i], best[i] = grid[k], h[k]
    return argmin, best


@pytest.mark.parametrize("p", [0.1, 0.3, 0.5, 0.8, 1.0])
@pytest.mark.parametrize("beta", [0.05, 0.4])
def test_gst_matches_brute_force_minimization_of_A9(p, beta):
    z = np.linspace(-3, 3, 241)
    s = gst(torch.tensor(z), beta, p, iters=60).numpy()
    argmin, best = _brute_force(z, beta, p)
    h = 0.5 * (s - z) ** 2 + beta * np.abs(s) ** p
    assert np.all(h <= best + 1e-9)  # never worse than the finest grid point
    tau = float(gst_threshold(torch.tensor(beta, dtype=torch.float64), p))
    far = np.abs(np.abs(z) - tau) > 1e-3  # away from the tie at the threshold, the minimizer is unique
    np.testing.assert_allclose(s[far], argmin[far], atol=2e-5)
    assert np.all(s[np.abs(z) <= tau] == 0)  # thresholded entries are exactly zero


def test_gst_threshold_is_beta_at_p_1_and_larger_below():
    beta = torch.tensor(0.3, dtype=torch.float64)
    assert float(gst_threshold(beta, 1.0)) == pytest.approx(0.3)
    for p in (0.2, 0.5, 0.9):
        tau = float(gst_threshold(beta, p))
        # (40): tau = (2β(1-p))^(1/(2-p)) + βp (2β(1-p))^((p-1)/(2-p))
        b = 2 * 0.3 * (1 - p)
        assert tau == pytest.approx(b ** (1 / (2 - p)) + 0.3 * p * b ** ((p - 1) / (2 - p)))


def test_gst_at_p_1_is_soft_thresholding():
    z = torch.linspace(-2, 2, 101, dtype=torch.float64)
    torch.testing.assert_close(gst(z, 0.5, 1.0), torch.sign(z) * torch.clamp(z.abs() - 0.5, min=0))


@pytest.mark.parametrize("p", [0.1, 0.5, 1.0])
def test_gst_gradients_are_finite_at_and_around_zero(p):
    beta = torch.tensor(0.2, dtype=torch.float64, requires_grad=True)
    tau = float(gst_threshold(beta.detach(), p))
    z = torch.tensor(
        [0.0, 1e-12, -1e-12, tau * 0.999, tau * 1.001, -tau * 1.001, 2.0],
        dtype=torch.float64,
        requires_grad=True,
    )
    out = gst(z, beta, p)
    out.sum().backward()
    assert torch.isfinite(z.grad).all() and torch.isfinite(beta.grad).all()
    assert z.grad[0] == 0 and out[0] == 0
    # Per-feature thresholds broadcast over rows.
    zz = torch.randn(5, 3, dtype=torch.float64, requires_grad=True)
    bb = torch.tensor([0.0, 0.1, 1.0], dtype=torch.float64, requires_grad=True)
    gst(zz, bb, p).pow(2).sum().backward()
    assert torch.isfinite(zz.grad).all() and torch.isfinite(bb.grad).all()


def test_gst_rejects_p_outside_0_1():
    for p in (1.5, 0.0, -0.5):
        with pytest.raises(ValueError, match="0 < p <= 1"):
            gst(torch.zeros(3), 0.1, p)


@pytest.mark.parametrize("p", [0.5, 1.0])
def test_gst_takes_a_float_threshold_in_the_dtype_of_z(p):
    z = torch.linspace(-1, 1, 201, dtype=torch.float64)
    assert torch.equal(gst(z, 0.1, p), gst(z, torch.tensor(0.1, dtype=torch.float64), p))
