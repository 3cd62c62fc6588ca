"""Observations of a rod: sampled frames, sparse noisy markers, and their reconstruction.

Two kinds of data:

* :class:`RodObservation` -- frames ``q(s) = (R, p)`` sampled along the rod
  (simulation, or a dense reconstruction), with the curvatures ``u`` taken
  from the frames by high-order differentiation of their logarithms.
* :class:`RodMarkers` -- what a motion-capture system gives (section 3.4,
  fig. 3.3): marker positions at a few arc lengths, and orientations at the
  ends and a few interior points, all noisy.

:func:`reconstruct` turns markers into an observation as the dissertation
does: cubic smoothing splines for the positions (smoothing by generalized
cross-validation), a spline on SO(3) through the measured orientations
(``scipy.spatial.transform.RotationSpline``), the frame's first axis turned
onto the positions' tangent (the rod is inextensible, its first body axis
is its tangent), and ``u`` from the reconstructed frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation, RotationSpline

__all__ = ["RodObservation", "RodMarkers", "observation", "markers", "reconstruct",
           "curvature_from_frames"]


def _check_frames(R, N, arg):
    R = np.asarray(R, dtype=float)
    if R.shape != (N, 3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"{arg} must be {N} finite 3x3 rotation matrices, got shape {R.shape}")
    err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
    bad = np.where((err > 1e-6) | (np.linalg.det(R) < 0))[0]
    if bad.size:
        raise ValueError(f"{arg}[{bad[0]}] is not a rotation matrix (R^T R - I up to "
                         f"{err[bad[0]]:.2g})")
    return R


def _check_arclength(s, arg, min_samples=2):
    s = np.asarray(s, dtype=float)
    if s.ndim != 1 or s.size < min_samples:
        raise ValueError(f"{arg} must be a 1-D array of at least {min_samples} arc lengths")
    if not np.all(np.isfinite(s)) or np.any(np.diff(s) <= 0):
        raise ValueError(f"{arg} must be finite and strictly increasing")
    if s[0] < -1e-12 or s[-1] > 1 + 1e-12:
        raise ValueError(f"{arg} must lie in [0, 1] (the rod's length is normalized to 1), "
                         f"got [{s[0]}, {s[-1]}]")
    return np.clip(s, 0.0, 1.0)


def curvature_from_frames(s: np.ndarray, R: np.ndarray, order: int = 6) -> np.ndarray:
    """``u = vee(R^T R')`` from sampled frames, to order ``h^order``.

    At each sample ``k``, the rotation vectors ``log(R_k^T R_j)`` of the
    ``order + 1`` nearest samples are fitted by a polynomial in ``s_j - s_k``;
    its slope at ``s_k`` is ``u(s_k)`` (the logarithm's derivative at the
    identity is the identity).  ``s: (N,)``, ``R: (N, 3, 3)`` -> ``(N, 3)``.
    """
    N = s.size
    w = min(order + 1, N)
    start = np.clip(np.arange(N) - w // 2, 0, N - w)
    idx = start[:, None] + np.arange(w)[None, :]                       # (N, w)
    Rk = Rotation.from_matrix(np.repeat(R, w, axis=0))
    Rj = Rotation.from_matrix(R[idx.ravel()])
    omega = (Rk.inv() * Rj).as_rotvec().reshape(N, w, 3)
    h = np.maximum(np.abs(s[idx] - s[:, None]).max(axis=1), 1e-300)
    x = (s[idx] - s[:, None]) / h[:, None]
    V = x[:, :, None] ** np.arange(w)[None, None, :]                  # (N, w, w)
    coef = np.linalg.solve(V, omega)                                   # (N, w, 3)
    return coef[:, 1, :] / h[:, None]


@dataclass
class RodObservation:
    """Frames sampled along a rod, in the frame of its clamped end (``q(0) = I``).

    Attributes
    ----------
    s : ndarray (N,)
    R : ndarray (N, 3, 3)
    p : ndarray (N, 3)
    u : ndarray (N, 3)
        Curvatures from the frames (or as given).
    base : ndarray (4, 4)
        The world pose of the clamped end the data were expressed in.
    """

    s: np.ndarray
    R: np.ndarray
    p: np.ndarray
    u: np.ndarray
    base: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __len__(self) -> int:
        return self.s.size

    @property
    def b(self) -> np.ndarray:
        """The observed end placement ``q(1)`` (last sample), ``(4, 4)``."""
        q = np.eye(4)
        q[:3, :3], q[:3, 3] = self.R[-1], self.p[-1]
        return q


def observation(s, R, p, u=None, *, base=None) -> RodObservation:
    """An observation from frames sampled along the rod.

    Parameters
    ----------
    s : array_like (N,)
        Arc lengths in [0, 1], increasing, from ``s[0] = 0`` (the clamped end).
    R : array_like (N, 3, 3)
        Orientations (rotation matrices).
    p : array_like (N, 3)
        Positions.
    u : array_like (N, 3), optional
        Curvatures if measured; default: from the frames
        (:func:`curvature_from_frames`, sixth order).
    base : array_like (4, 4), optional
        World pose of the clamped end.  Default: the first frame and position,
        so the data are re-expressed with ``q(0) = I`` as the model has it.

    Returns
    -------
    RodObservation
    """
    s = _check_arclength(s, "s", min_samples=8)
    N = s.size
    if abs(s[0]) > 1e-12:
        raise ValueError(f"s must start at the clamped end s = 0, got s[0] = {s[0]}")
    R = _check_frames(R, N, "R")
    p = np.asarray(p, dtype=float)
    if p.shape != (N, 3) or not np.all(np.isfinite(p)):
        raise ValueError(f"p must be {N} finite positions (N, 3), got shape {p.shape}")
    if base is None:
        base = np.eye(4)
        base[:3, :3], base[:3, 3] = R[0], p[0]
    base = np.asarray(base, dtype=float)
    if base.shape != (4, 4):
        raise ValueError(f"base must be a 4x4 homogeneous matrix, got shape {base.shape}")
    R0, p0 = base[:3, :3], base[:3, 3]
    R = np.einsum("ji,njk->nik", R0, R)
    p = (p - p0) @ R0
    if u is None:
        u = curvature_from_frames(s, R)
    else:
        u = np.asarray(u, dtype=float)
        if u.shape != (N, 3) or not np.all(np.isfinite(u)):
            raise ValueError(f"u must be {N} finite curvature vectors (N, 3), got {u.shape}")
    return RodObservation(s, R, p, u, base)


@dataclass
class RodMarkers:
    """Sparse, noisy measurements of a rod, in the frame of its clamped end.

    Attributes
    ----------
    marker_s : ndarray (K,)
        Arc lengths of the position markers.
    positions : ndarray (K, 3)
    frame_s : ndarray (F,)
        Arc lengths of the measured orientations.
    frames : ndarray (F, 3, 3)
    base : ndarray (4, 4)
        World pose of the clamped end.
    """

    marker_s: np.ndarray
    positions: np.ndarray
    frame_s: np.ndarray
    frames: np.ndarray
    base: np.ndarray = field(default_factory=lambda: np.eye(4))

    @property
    def b(self) -> np.ndarray:
        """The measured end placement: the frame at s = 1 and the marker there, if both exist."""
        if self.frame_s[-1] < 1 - 1e-12 or self.marker_s[-1] < 1 - 1e-12:
            raise ValueError("the markers have no frame and position at s = 1 (the gripper)")
        q = np.eye(4)
        q[:3, :3], q[:3, 3] = self.frames[-1], self.positions[-1]
        return q


def markers(marker_s, positions, frames=None, *, base=None) -> RodMarkers:
    """Motion-capture style data: marker positions and a few orientations.

    Parameters
    ----------
    marker_s : array_like (K,)
        Arc lengths of the markers in [0, 1] (K >= 4).
    positions : array_like (K, 3)
    frames : dict {float: (3, 3)}, optional
        Orientations measured at some arc lengths (the ends, a few interior
        points), e.g. ``{0.0: R0, 0.5: Rmid, 1.0: R1}``.
    base : array_like (4, 4), optional
        World pose of the clamped end (s = 0); default identity (the data are
        already expressed in the clamp's frame).

    Returns
    -------
    RodMarkers
    """
    ms = _check_arclength(marker_s, "marker_s", min_samples=4)
    K = ms.size
    pos = np.asarray(positions, dtype=float)
    if pos.shape != (K, 3) or not np.all(np.isfinite(pos)):
        raise ValueError(f"positions must be {K} finite points (K, 3), got shape {pos.shape}")
    frames = {} if frames is None else dict(frames)
    if not isinstance(frames, dict):
        raise ValueError("frames must be a dict {arc length: 3x3 rotation matrix}")
    fs = np.array(sorted(float(k) for k in frames), dtype=float)
    if fs.size:
        fs = _check_arclength(fs, "frames' arc lengths", min_samples=1)
    F = np.array([np.asarray(frames[k], float) for k in sorted(frames, key=float)]) \
        if fs.size else np.zeros((0, 3, 3))
    F = _check_frames(F, fs.size, "frames") if fs.size else F
    base = np.eye(4) if base is None else np.asarray(base, dtype=float)
    if base.shape != (4, 4):
        raise ValueError(f"base must be a 4x4 homogeneous matrix, got shape {base.shape}")
    R0, p0 = base[:3, :3], base[:3, 3]
    return RodMarkers(ms, (pos - p0) @ R0, fs, np.einsum("ji,njk->nik", R0, F), base)


def _align_first_axis(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Turn each frame by the smallest rotation taking its first axis onto ``t``."""
    x = R[:, :, 0]
    axis = np.cross(x, t)
    sin = np.linalg.norm(axis, axis=1)
    cos = np.einsum("ni,ni->n", x, t)
    angle = np.arctan2(sin, cos)
    rv = axis * (angle / np.where(sin > 0, sin, 1.0))[:, None]
    return Rotation.from_rotvec(rv).as_matrix() @ R


def reconstruct(m: RodMarkers, s=None, *, smoothing="gcv") -> RodObservation:
    """A dense observation from markers (the dissertation's reconstruction, section 3.4).

    Parameters
    ----------
    m : RodMarkers
        With at least two frames (one at s = 0 is taken as the identity when
        absent: the clamp).
    s : array_like, optional
        Arc lengths of the result (default 201 points on [0, 1]).
    smoothing : "gcv" or float
        Smoothing parameter of the position splines
        (``scipy.interpolate.make_smoothing_spline``'s ``lam``, natural cubic
        smoothing splines); "gcv" chooses it by generalized cross-validation
        per coordinate; 0 interpolates (not-a-knot cubic, for exact data).

    Returns
    -------
    RodObservation
    """
    from scipy.interpolate import make_interp_spline, make_smoothing_spline

    s = np.linspace(0.0, 1.0, 201) if s is None else _check_arclength(s, "s", 8)
    ms, pos = m.marker_s, m.positions
    if ms[0] > 1e-12:          # the clamp: position 0 at s = 0
        ms, pos = np.concatenate([[0.0], ms]), np.vstack([np.zeros(3), pos])
    if smoothing == "gcv":
        splines = [make_smoothing_spline(ms, pos[:, j]) for j in range(3)]
    elif float(smoothing) == 0.0:
        # Exact data: interpolate, with not-a-knot ends (a natural spline's zero
        # second derivative at the ends would bend the tangent there).
        splines = [make_interp_spline(ms, pos[:, j], k=3) for j in range(3)]
    else:
        splines = [make_smoothing_spline(ms, pos[:, j], lam=float(smoothing)) for j in range(3)]
    p = np.column_stack([sp(s) for sp in splines])
    dp = np.column_stack([sp.derivative()(s) for sp in splines])
    t = dp / np.linalg.norm(dp, axis=1, keepdims=True)
    fs, F = m.frame_s, m.frames
    if fs.size == 0 or fs[0] > 1e-12:
        fs, F = np.concatenate([[0.0], fs]), np.concatenate([np.eye(3)[None], F])
    if fs.size < 2:
        raise ValueError("reconstruct needs orientations at two arc lengths at least "
                         "(the clamp and the gripper)")
    rot = RotationSpline(fs, Rotation.from_matrix(F))
    Rs = _align_first_axis(rot(s).as_matrix(), t)
    p = p - p[0]
    return observation(s, Rs, p, base=np.eye(4))
