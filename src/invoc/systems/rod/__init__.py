"""The Kirchhoff elastic rod on SE(3) (chapter 3): shapes, stability, stiffness learning.

A thin inextensible rod of unit length, clamped at ``q(0) = I`` and held by
a gripper at ``q(1) = b``, rests in a local minimum of the elastic energy
``1/2 integral (c1 u1^2 + c2 u2^2 + c3 u3^2) ds`` (eq. 3.2).  This package
gives the forward side (shapes from the chart ``a = mu(0)``, shooting to a
placement, the stability test of Bretl and McCarthy), observations (frames,
or sparse noisy markers and their spline reconstruction) and the inverse
side through :func:`invoc.fit`:

>>> import numpy as np, invoc
>>> from invoc.systems import rod
>>> shape = rod.solve_shape([0.77, 1.0, 1.0], [0.5, -2.0, 3.0, -1.0, 4.0, -2.0])
>>> obs = rod.observation(shape.s, shape.R, shape.p)
>>> r = invoc.fit(rod.problem(), obs, method="residual", normalization_index=1)
>>> bool(np.allclose(r.weights, [0.77, 1.0, 1.0], atol=1e-8))
True

Modules: :mod:`._se3` (group operations, Magnus integrator), :mod:`._shape`
(costate, shapes, shooting, stability), :mod:`._observe` (observations,
markers, reconstruction), :mod:`._ioc` (residual method), :mod:`._eiv`
(errors-in-variables on markers, with standard errors), :mod:`._prior`
(Mombaur, Abbeel, Ratliff through shooting), :mod:`._cable` (the lab-like
synthetic steel cable with gravity).
"""

from ._eiv import design_standard_errors
from ._observe import (RodMarkers, RodObservation, curvature_from_frames, markers, observation,
                       reconstruct)
from ._problem import RodProblem, ambient_problem, ambient_trajectory, problem
from ._shape import RodShape, conjugate_points, is_stable, shoot, solve_shape

__all__ = ["problem", "RodProblem", "solve_shape", "RodShape", "shoot", "is_stable",
           "conjugate_points", "observation", "RodObservation", "markers", "RodMarkers",
           "reconstruct", "curvature_from_frames", "ambient_problem", "ambient_trajectory",
           "design_standard_errors"]
