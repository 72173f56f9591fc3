"""Simulated instruments and the pose computations real instruments need.

* :func:`fit_pose_to_points` -- the rigid transform that best maps known
  target positions (platform frame) onto measured points (Kabsch/Horn SVD
  fit, batched). Exact on noise-free points; unbiased to first order on noisy
  ones.
* :func:`pose_from_distances` -- the pose from sphere-to-sphere distances
  between spheres on the platform and spheres on the base (the paper's
  Section 5.3 CMM set-up), by Gauss-Newton, with the pose covariance
  propagated from the distance noise, ``σ² (JᵀJ)⁻¹``.
* Instruments turn true poses into measured ones with Gaussian noise:
  :class:`PointsInstrument` (≥3 targets, e.g. tracker/CMM points),
  :class:`PositionInstrument` (one target, position only),
  :class:`PoseInstrument` (a 6-D tracker reporting the pose itself),
  :class:`DistanceInstrument` (CMM distances).

Pose errors and covariances use the base-frame rotation vector convention of
:func:`pincal.rotations.pose_error`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pincal.exceptions import ConvergenceError, InputError, UsageError
from pincal.rotations import matrix_to_rpy, pose_to_transform, so3_exp

__all__ = [
    "fit_pose_to_points",
    "pose_from_distances",
    "Instrument",
    "PointsInstrument",
    "PositionInstrument",
    "PoseInstrument",
    "DistanceInstrument",
    "InstrumentReading",
    "default_targets",
    "draw_noise",
]

Array = NDArray[np.float64]


def fit_pose_to_points(targets_platform: ArrayLike, points_measured: ArrayLike) -> Array:
    """Poses (N, 6) mapping ``targets_platform`` (k, 3) onto ``points_measured`` (N, k, 3).

    Least-squares rigid fit (Kabsch/Horn): ``min Σ_j |R p_j + t - m_j|²``,
    with the reflection case excluded. Needs ``k ≥ 3`` non-collinear targets.
    """
    p = np.asarray(targets_platform, dtype=float)
    m = np.asarray(points_measured, dtype=float)
    if m.ndim == 2:
        m = m[None]
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 3 or m.shape[1:] != p.shape:
        raise InputError(f"targets {p.shape} and points {m.shape}: need (k, 3) and (N, k, 3), k >= 3")
    pc = p.mean(axis=0)
    sv = np.linalg.svd(p - pc, compute_uv=False)
    if sv[1] < 1e-9 * max(sv[0], 1e-300):
        raise InputError("targets are collinear: the rotation about their line is undetermined")
    mc = m.mean(axis=1)
    H = np.einsum("ki,nkj->nij", p - pc, m - mc[:, None, :])  # Σ p_j m_jᵀ
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, 1, 2) @ np.swapaxes(U, 1, 2)))
    D = np.zeros((m.shape[0], 3, 3))
    D[:, 0, 0] = 1.0
    D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    R = np.swapaxes(Vt, 1, 2) @ D @ np.swapaxes(U, 1, 2)
    t = mc - np.einsum("nij,j->ni", R, pc)
    return np.concatenate([t, matrix_to_rpy(R)], axis=1)


def _distances(pose: Array, spheres_platform: Array, spheres_base: Array) -> tuple[Array, Array]:
    """Distances (k*l,) and their Jacobian w.r.t. the pose twist [δt, δω] (k*l, 6)."""
    R, t = pose_to_transform(pose)
    world = spheres_platform @ R.T + t  # (k, 3)
    diff = world[:, None, :] - spheres_base[None, :, :]  # (k, l, 3)
    d = np.linalg.norm(diff, axis=-1)
    u = diff / d[..., None]
    lever = (world - t)[:, None, :]  # R p_j
    J = np.concatenate([u, np.cross(np.broadcast_to(lever, u.shape), u)], axis=-1)
    return d.reshape(-1), J.reshape(-1, 6)


def pose_from_distances(
    spheres_platform: ArrayLike,
    spheres_base: ArrayLike,
    distances: ArrayLike,
    initial_pose: ArrayLike,
    *,
    sigma: float = 0.0,
    tol: float = 1e-13,
    max_iter: int = 30,
) -> tuple[Array, Array]:
    """Pose (6,) and covariance (6, 6) from distances ``|R p_j + t - q_k|`` (k*l,) [m].

    Gauss-Newton from ``initial_pose`` (e.g. the commanded pose); the
    covariance is ``sigma² (JᵀJ)⁻¹`` at the solution (zeros if ``sigma`` is 0).
    """
    p = np.asarray(spheres_platform, dtype=float)
    q = np.asarray(spheres_base, dtype=float)
    dist = np.asarray(distances, dtype=float).reshape(-1)
    if dist.size != p.shape[0] * q.shape[0] or dist.size < 6:
        raise InputError(f"{dist.size} distances for {p.shape[0]} x {q.shape[0]} spheres; need all "
                         "pairs and at least 6")
    pose = np.array(initial_pose, dtype=float)
    R, t = pose_to_transform(pose)
    for _ in range(max_iter):
        d, J = _distances(np.concatenate([t, matrix_to_rpy(R)]), p, q)
        r = dist - d
        step, *_ = np.linalg.lstsq(J, r, rcond=None)
        t = t + step[:3]
        R = so3_exp(step[3:]) @ R
        if np.max(np.abs(step)) < tol:
            break
    else:
        raise ConvergenceError("pose from distances did not converge; check the sphere layout "
                               "and the initial pose")
    pose = np.concatenate([t, matrix_to_rpy(R)])
    _, J = _distances(pose, p, q)
    JtJ = J.T @ J
    cond = np.linalg.cond(JtJ)
    if cond > 1e12:
        raise InputError(f"the sphere layout does not determine the pose (condition {cond:.3g})")
    return pose, sigma**2 * np.linalg.inv(JtJ)


@dataclass
class InstrumentReading:
    """Measured poses (N, 6), which components are measured, optional covariances (N, 6, 6)."""

    poses: Array
    components: tuple[bool, ...]
    covariance: Array | None = None


class Instrument:
    """Turns true poses into measured ones."""

    name = "instrument"
    components: tuple[bool, ...] = (True,) * 6

    def measure(self, true_poses: Array, rng: np.random.Generator,
                commanded: Array | None = None) -> InstrumentReading:
        """Measured poses of ``true_poses`` (N, 6).

        Simulations call this on blocks of rows (bounded memory) and expect the same
        numbers as one call: draw the noise row after row (one array whose rows are the
        poses, or one draw per row), never once per call.
        """
        raise NotImplementedError

    def describe(self) -> dict:
        return {"instrument": self.name}


def default_targets(radius: float) -> Array:
    """Three targets at 120° on a circle of ``radius`` [m] in the platform plane, plus one
    raised above the centre (four non-coplanar points)."""
    ang = np.radians([90.0, 210.0, 330.0])
    pts = np.c_[radius * np.cos(ang), radius * np.sin(ang), np.zeros(3)]
    return np.vstack([pts, [0.0, 0.0, 0.5 * radius]])


def target_instrument(kind: str, *, target_radius: float, rot_length: float, sigma: float,
                      distribution: str = "gaussian", targets: Array | None = None
                      ) -> Instrument | None:
    """The instruments of targets on the measured body that any mechanism offers: ``points``
    (``targets`` [m], default :func:`default_targets` on ``target_radius``), ``position``
    (the first target, default the body's origin), ``pose`` (rotations weighted by
    ``rot_length`` [m/rad]); ``None`` for another ``kind`` (the mechanism's own, or none)."""
    if kind == "points":
        T = default_targets(target_radius) if targets is None else np.asarray(targets, dtype=float)
        if len(T) < 3:
            raise UsageError("a points instrument needs at least 3 targets")
        return PointsInstrument(T, sigma, distribution)
    if kind == "position":
        return PositionInstrument(np.zeros(3) if targets is None else np.asarray(targets)[0],
                                  sigma, distribution)
    if kind == "pose":
        return PoseInstrument(sigma, rot_length, distribution)
    return None


def draw_noise(rng: np.random.Generator, sigma: float, shape: tuple[int, ...],
               distribution: str = "gaussian") -> Array:
    """Noise of standard deviation ``sigma``: Gaussian, or uniform on ``±sqrt(3) sigma``
    (a bounded instrument error with the same standard deviation)."""
    if distribution == "gaussian":
        return rng.normal(0.0, sigma, shape)
    if distribution == "uniform":
        h = np.sqrt(3.0) * sigma
        return rng.uniform(-h, h, shape)
    raise InputError(f"noise distribution {distribution!r}: valid: gaussian, uniform")


@dataclass
class PointsInstrument(Instrument):
    """Targets on the platform measured as 3-D points with noise σ per coordinate
    (Gaussian, or uniform with the same σ)."""

    targets_platform: Array
    sigma: float
    distribution: str = "gaussian"
    name: str = field(default="points", init=False)

    def __post_init__(self) -> None:
        self.targets_platform = np.asarray(self.targets_platform, dtype=float)
        if self.targets_platform.ndim != 2 or self.targets_platform.shape[0] < 3:
            raise InputError("points instrument: need at least 3 targets (k, 3)")
        if not self.sigma >= 0:
            raise InputError(f"noise sigma must be >= 0, got {self.sigma}")

    def measure(self, true_poses: Array, rng: np.random.Generator,
                commanded: Array | None = None) -> InstrumentReading:
        R, t = pose_to_transform(true_poses)
        pts = np.einsum("nij,kj->nki", R, self.targets_platform) + t[:, None, :]
        if self.sigma > 0:
            pts = pts + draw_noise(rng, self.sigma, pts.shape, self.distribution)
        return InstrumentReading(fit_pose_to_points(self.targets_platform, pts), (True,) * 6)

    def describe(self) -> dict:
        return {"instrument": self.name, "sigma_m": self.sigma, "distribution": self.distribution,
                "targets_platform_m": self.targets_platform.tolist()}


@dataclass
class PoseInstrument(Instrument):
    """An instrument that reports the pose directly, each component with its own noise:
    ``sigma`` [m] on positions, ``sigma / length`` [rad] on the rotation vector (a
    6-D tracker). With ``distribution="uniform"`` every residual row has a bounded,
    independent error -- the case the L∞ fit is made for."""

    sigma: float
    length: float
    distribution: str = "gaussian"
    name: str = field(default="pose", init=False)

    def measure(self, true_poses: Array, rng: np.random.Generator,
                commanded: Array | None = None) -> InstrumentReading:
        if self.sigma <= 0:
            return InstrumentReading(np.array(true_poses, dtype=float), (True,) * 6)
        n = draw_noise(rng, self.sigma, true_poses.shape, self.distribution)
        R, t = pose_to_transform(true_poses)
        R = so3_exp(n[:, 3:] / self.length) @ R
        return InstrumentReading(np.concatenate([t + n[:, :3], matrix_to_rpy(R)], axis=1), (True,) * 6)

    def describe(self) -> dict:
        return {"instrument": self.name, "sigma_m": self.sigma, "sigma_rad": self.sigma / self.length,
                "distribution": self.distribution}


@dataclass
class PositionInstrument(Instrument):
    """One target (a tracker reflector) at ``target_platform``: position only."""

    target_platform: Array
    sigma: float
    distribution: str = "gaussian"
    name: str = field(default="position", init=False)
    components: tuple[bool, ...] = field(default=(True, True, True, False, False, False), init=False)

    def measure(self, true_poses: Array, rng: np.random.Generator,
                commanded: Array | None = None) -> InstrumentReading:
        R, t = pose_to_transform(true_poses)
        pt = np.einsum("nij,j->ni", R, np.asarray(self.target_platform, dtype=float)) + t
        if self.sigma > 0:
            pt = pt + draw_noise(rng, self.sigma, pt.shape, self.distribution)
        poses = np.zeros_like(true_poses)
        poses[:, :3] = pt
        return InstrumentReading(poses, self.components)

    def describe(self) -> dict:
        return {"instrument": self.name, "sigma_m": self.sigma,
                "target_platform_m": np.asarray(self.target_platform).tolist()}


@dataclass
class DistanceInstrument(Instrument):
    """A CMM measuring distances between platform spheres and base spheres (paper 5.3)."""

    spheres_platform: Array
    spheres_base: Array
    sigma: float
    distribution: str = "gaussian"
    name: str = field(default="distances", init=False)

    def __post_init__(self) -> None:
        self.spheres_platform = np.asarray(self.spheres_platform, dtype=float)
        self.spheres_base = np.asarray(self.spheres_base, dtype=float)

    def measure(self, true_poses: Array, rng: np.random.Generator,
                commanded: Array | None = None) -> InstrumentReading:
        n = true_poses.shape[0]
        guesses = true_poses if commanded is None else commanded
        poses = np.empty((n, 6))
        cov = np.empty((n, 6, 6))
        for k in range(n):
            d, _ = _distances(true_poses[k], self.spheres_platform, self.spheres_base)
            if self.sigma > 0:
                d = d + draw_noise(rng, self.sigma, d.shape, self.distribution)
            poses[k], cov[k] = pose_from_distances(self.spheres_platform, self.spheres_base, d,
                                                   guesses[k], sigma=self.sigma)
        return InstrumentReading(poses, (True,) * 6, cov)

    def describe(self) -> dict:
        return {"instrument": self.name, "sigma_m": self.sigma,
                "spheres_platform_m": self.spheres_platform.tolist(),
                "spheres_base_m": self.spheres_base.tolist()}

    @staticmethod
    def default(radius_platform: float, height_base: float, sigma: float) -> DistanceInstrument:
        """Three spheres at 120° on the platform, three on a stand above the base."""
        a = np.radians([90.0, 210.0, 330.0])
        sp = np.c_[0.6 * radius_platform * np.cos(a), 0.6 * radius_platform * np.sin(a), np.zeros(3)]
        b = a + np.pi / 3
        sb = np.c_[1.2 * radius_platform * np.cos(b), 1.2 * radius_platform * np.sin(b),
                   np.full(3, height_base)]
        return DistanceInstrument(sp, sb, sigma)
