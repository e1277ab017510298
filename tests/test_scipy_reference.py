"""Self-checks of the SciPy reference closed loop (tests/reference/scipy_collinear.py).

The reference must be trustworthy on its own before it is used to judge the project's
simulation: its pseudo-inverse is the Moore-Penrose one, the commanded products deliver the
demanded length accelerations, and its 24 h answer does not depend on the tolerance or method.
"""

import numpy as np
import pytest
from reference.scipy_collinear import (
    PAPER,
    ModelParams,
    closed_loop_rhs,
    control_matrix,
    drift,
    min_norm_products,
    paper_smc_products,
    simulate,
    simulate_paper,
)

DAY = 86400.0


def test_min_norm_products_is_the_pseudo_inverse():
    rng = np.random.default_rng(3)
    for debye in (np.inf, 150.0):
        p = ModelParams(debye_length_m=debye)
        for _ in range(10):
            x = np.r_[rng.uniform(-0.5, 0.5, 2), rng.uniform(10, 80, 2), rng.normal(0, 1e-4, 4)]
            v = rng.normal(0, 1e-6, 4)
            g = control_matrix(x, p)
            u = min_norm_products(x, v, p)
            np.testing.assert_allclose(u, np.linalg.pinv(g) @ v, rtol=1e-9, atol=0)
            np.testing.assert_allclose((g @ u)[2:], v[2:], rtol=1e-12)
            assert np.all((g @ u)[:2] == 0.0)


def test_closed_loop_lengths_follow_the_sliding_mode_demand():
    """With d_hat = d, l'' = -c e' - xi s/(|s| + delta) exactly (f and d cancel)."""
    t, x = 1234.5, np.array([0.05, -0.02, 40.7, 30.4, 1e-6, -2e-6, -1e-3, 2e-4])
    dx = closed_loop_rhs(t, x, PAPER)
    g = PAPER.gains
    for i in (2, 3):
        e, ed = x[i] - PAPER.target[i], x[4 + i]
        s = g.c[i] * e + ed
        expected = -g.c[i] * ed - g.xi[i] * s / (abs(s) + g.delta[i])
        assert dx[4 + i] == pytest.approx(expected, rel=1e-9, abs=1e-20)
    # The angles receive no control: they follow the drift plus the (zero) angle disturbance.
    np.testing.assert_allclose(dx[4:6], drift(x, PAPER.params)[:2], rtol=1e-14)
    u = paper_smc_products(t, x)
    g, f, d = control_matrix(x), drift(x), PAPER.disturbance(t)
    np.testing.assert_allclose((f + g @ u + d)[2:], dx[6:], rtol=1e-12)


@pytest.mark.slow
def test_paper_run_is_tolerance_and_method_independent():
    """24 h of the paper's loop: DOP853 at rtol 1e-12 vs 1e-9, and vs Radau; see the docstring."""
    t_eval = np.linspace(0.0, DAY, 25)
    t, X = simulate_paper(t_eval=t_eval)
    assert X.shape == (25, 8) and t[-1] == DAY
    _, X_loose = simulate(PAPER, DAY, t_eval, rtol=1e-9, atol=1e-12)
    _, X_radau = simulate(PAPER, DAY, t_eval, rtol=1e-10, atol=1e-13, method="Radau")
    for other in (X_loose, X_radau):
        assert np.abs(other[:, :2] - X[:, :2]).max() < 1e-10
        assert np.abs(other[:, 2:4] - X[:, 2:4]).max() < 1e-8
    # The lengths settle on the target, the angles do not (undamped libration).
    np.testing.assert_allclose(X[-1, 2:4], [40.0, 30.0], atol=1e-9)
    assert abs(X[-1, 0]) > 0.05


def test_simulate_paper_overrides():
    t, X = simulate_paper(600.0, x0=(0, 0, 40.0, 30.0, 0, 0, 0, 0), disturbance_known=False)
    # Starting on target, an unknown disturbance of ~1e-6 m/s^2 moves the lengths only a little.
    assert np.abs(X[:, 2:4] - [40.0, 30.0]).max() < 1e-3
    # theta stays exactly 0 (no out-of-plane forcing); psi only moves through eta ~ l' / l.
    assert np.abs(X[:, 0]).max() == 0.0
    assert np.abs(X[:, 1]).max() < 1e-6
