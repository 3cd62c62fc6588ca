"""The shooting Cramer-Rao bound against linear regression's closed form.

``zdot = theta`` sampled with noise sigma is the line ``y = z0 + theta t``:
``var(theta) = sigma^2 / sum (t - mean t)^2`` with ``z0`` unknown, and
``sigma^2 / sum t^2`` under the end condition ``z(tf) = theta tf`` (which
pins ``z0 = 0``), the textbook regression variances.
"""

import casadi as ca
import numpy as np

from invoc.ioc.cramer_rao import pooled_covariance, shooting_bound


def test_bound_of_a_line_with_and_without_an_end_condition():
    t = np.linspace(0.0, 2.0, 21)
    sigma = 0.1
    free, nominal = shooting_bound(lambda z, th: th, lambda z, th: ca.SX(0, 1), 1, 1, [0.5],
                                   [0.2], t, [0], [sigma])
    np.testing.assert_allclose(nominal[:, 0], 0.2 + 0.5 * t, atol=1e-10)
    np.testing.assert_allclose(free[0, 0], sigma ** 2 / np.sum((t - t.mean()) ** 2), rtol=1e-8)
    pinned, _ = shooting_bound(lambda z, th: th, lambda z, th: z - th * t[-1], 1, 1, [0.5],
                               [0.0], t, [0], [sigma])
    np.testing.assert_allclose(pinned[0, 0], sigma ** 2 / np.sum(t ** 2), rtol=1e-8)
    # Four such records: a quarter of the variance.
    np.testing.assert_allclose(pooled_covariance([free] * 4), free / 4, rtol=1e-12)
