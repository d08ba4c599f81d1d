"""Uncertain inputs (paper step 1): the unscented transform of beam points.

Each training point is a point at distance ``t * r`` along a beam, where ``r`` is the measured
range and ``0 < t <= 1`` (``t = 1`` for the hit itself). Its input is the 5-vector
``z = (px, py, theta, r, phi)`` with covariance ``blockdiag(S_pose, s_r^2, s_phi^2)``; the
world point is ``f(z) = p + R(theta) m_xy + t r (cos(theta + m_theta + phi), sin(...))``
(``docs/architecture.md``, step 1). The unscented transform of ``f`` gives the point's mean
``[2]`` and covariance ``[2, 2]``. In 3-D the input is the 9-vector ``(pose [6], r, azimuth,
elevation)`` with covariance ``blockdiag(S_pose, s_r^2, s_phi^2, s_phi^2)``, ``f`` is
:func:`gpom.core.geometry.beam_points` in 3-D, and the point's mean is ``[3]``, its covariance
``[3, 3]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gpom.core.geometry import beam_points, directions, rotation_matrix

__all__ = ["HEADING_STD_LIMIT", "UnscentedTransform", "beam_jacobians", "psd_sqrt"]

#: The regime of the unscented transform: up to this angular standard deviation [rad] of a
#: beam (its pose's heading and its bearing together) a point's covariance is within 5% of the
#: true one (Frobenius norm; 1.2% at 0.1 rad, whatever the range). Beyond it the transform
#: overstates the spread along the beam, which for a Gaussian heading is the small
#: ``r^2 (1 - exp(-s^2))^2 / 2`` and here three times that, and understates the spread
#: across it: at 0.3 rad the covariance errs by 11%, at 0.5 rad by 31%
#: (``tests/test_uncertainty.py`` checks the two ends against the closed form). Training
#: points warn once when a scan's beams go beyond it.
HEADING_STD_LIMIT = 0.2


def psd_sqrt(cov: np.ndarray) -> np.ndarray:
    """A square root ``A`` with ``A @ A.T == cov`` of PSD matrices ``[..., d, d]``.

    Works for singular matrices (a zero covariance gives a zero root), unlike Cholesky.
    """
    w, v = np.linalg.eigh(cov)
    return v * np.sqrt(np.clip(w, 0.0, None))[..., None, :]


#: The sigma points of a 3-D beam point that move its own inputs (range, azimuth, elevation), and
#: the mean's, in :meth:`UnscentedTransform._beam_sigma_points_3d`'s order.
_OWN_SIGMAS = np.array([0, 7, 8, 9, 16, 17, 18])


def _folded(wm: np.ndarray, wc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 19 sigma weights of a 3-D beam point folded onto :data:`_OWN_SIGMAS`: the 12 pose
    sigma points (equal to the mean's when the pose is exact) added to the mean's weight."""
    pose = np.setdiff1d(np.arange(19), _OWN_SIGMAS)
    fm, fc = wm[_OWN_SIGMAS].copy(), wc[_OWN_SIGMAS].copy()
    fm[0] += wm[pose].sum()
    fc[0] += wc[pose].sum()
    return fm, fc


@dataclass(frozen=True)
class UnscentedTransform:
    """Scaled unscented transform (Julier; van der Merwe) with non-negative weights by default.

    ``alpha = 1, kappa = 0`` puts the ``2n`` sigma points at ``+-sqrt(n)`` standard deviations
    and gives the central point zero mean weight; ``beta = 2`` is optimal for Gaussian inputs.
    """

    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0

    def weights(self, n: int) -> tuple[np.ndarray, np.ndarray, float]:
        """Mean weights ``[2n+1]``, covariance weights ``[2n+1]`` and the spread ``sqrt(n+lam)``."""
        lam = self.alpha**2 * (n + self.kappa) - n
        wm = np.full(2 * n + 1, 1.0 / (2.0 * (n + lam)))
        wc = wm.copy()
        wm[0] = lam / (n + lam)
        wc[0] = wm[0] + 1.0 - self.alpha**2 + self.beta
        return wm, wc, float(np.sqrt(n + lam))

    def sigma_points(self, mean: np.ndarray, root: np.ndarray) -> np.ndarray:
        """Sigma points ``[N, 2n+1, n]`` of Gaussians ``mean [N, n]`` whose covariances are
        ``root @ root.T`` (``root [N, n, n]``, any square root, e.g. :func:`psd_sqrt`)."""
        n = mean.shape[-1]
        _, _, spread = self.weights(n)
        offsets = spread * root.swapaxes(-1, -2)  # [N, n, n], rows are the offsets
        return np.concatenate(
            [mean[:, None, :], mean[:, None] + offsets, mean[:, None] - offsets], axis=1
        )

    def transform_beam_points(
        self,
        pose: np.ndarray,
        pose_cov: np.ndarray,
        ranges: np.ndarray,
        bearings: np.ndarray,
        range_std: np.ndarray,
        bearing_std: np.ndarray,
        fraction: np.ndarray,
        mount: np.ndarray,
        scan: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Mean ``[N, d]`` and covariance ``[N, d, d]`` of points at ``fraction * range`` on
        beams.

        ``pose [S, P]``, ``pose_cov [S, P, P]`` and ``mount [S, P]`` are per scan (``P`` 3 in
        2-D, 6 in 3-D) and ``scan [N]`` says which scan each point is from (default: one scan
        per point); ``bearings`` are ``[N]`` (2-D) or ``[N, 2]`` (3-D: azimuth, elevation,
        each with ``bearing_std``), the other arguments ``[N]``. Points with no noise at all
        skip the transform: they are exact.
        """
        n_pts = ranges.shape[0]
        n_pose = pose.shape[-1]
        dim = 2 if n_pose == 3 else 3
        scan = np.arange(n_pts) if scan is None else scan
        pose_root = psd_sqrt(pose_cov)  # once per scan, not per point
        exact_scan = ~np.any(pose_cov != 0, axis=(1, 2))
        exact = exact_scan[scan] & (range_std == 0) & (bearing_std == 0)
        mu = beam_points(pose[scan], mount[scan], fraction * ranges, bearings)
        cov = np.zeros((n_pts, dim, dim))
        noisy = np.flatnonzero(~exact)
        if noisy.size == 0:
            return mu, cov
        sc = scan[noisy]
        angles = bearings[noisy].reshape(noisy.size, -1)  # [K, 1] or [K, 2]
        n_in = n_pose + 1 + angles.shape[1]
        if dim == 3:  # the same sigma points, each pose's rotations once (not per point)
            pts = self._beam_sigma_points_3d(
                pose,
                pose_root,
                mount,
                sc,
                ranges[noisy],
                angles,
                range_std[noisy],
                bearing_std[noisy],
                fraction[noisy],
            )
        else:
            pts = self._beam_sigma_points_2d(
                pose,
                pose_root,
                mount,
                sc,
                ranges[noisy],
                angles[:, 0],
                range_std[noisy],
                bearing_std[noisy],
                fraction[noisy],
            )
        wm, wc, _ = self.weights(n_in)
        if dim == 3:
            # a scan told its pose exactly has its 12 pose sigma points at the mean point: the
            # sums need them once, weighted 12 times (the same transform, 7 points not 19)
            told = exact_scan[sc]
            for rows, idx, w_m, w_c in (
                (np.flatnonzero(told), _OWN_SIGMAS, *_folded(wm, wc)),
                (np.flatnonzero(~told), slice(None), wm, wc),
            ):
                if rows.size == 0:
                    continue
                sub = pts[rows][:, idx]
                m = np.einsum("k,nkd->nd", w_m, sub)
                dev = sub - m[:, None, :]
                c = np.einsum("nki,nkj->nij", dev * w_c[None, :, None], dev)
                mu[noisy[rows]] = m
                cov[noisy[rows]] = 0.5 * (c + c.swapaxes(1, 2))
            return mu, cov
        m = np.einsum("k,nkd->nd", wm, pts)
        dev = pts - m[:, None, :]
        w = dev * wc[None, :, None]
        mu[noisy] = m
        # the three entries of each symmetric 2x2 (a three-operand einsum is 5x slower)
        xy = np.einsum("nk,nk->n", w[..., 0], dev[..., 1])
        cov[noisy, 0, 0] = np.einsum("nk,nk->n", w[..., 0], dev[..., 0])
        cov[noisy, 1, 1] = np.einsum("nk,nk->n", w[..., 1], dev[..., 1])
        cov[noisy, 0, 1] = cov[noisy, 1, 0] = xy
        return mu, cov

    def _beam_sigma_points_2d(
        self,
        pose: np.ndarray,
        pose_root: np.ndarray,
        mount: np.ndarray,
        sc: np.ndarray,
        ranges: np.ndarray,
        bearings: np.ndarray,
        range_std: np.ndarray,
        bearing_std: np.ndarray,
        fraction: np.ndarray,
    ) -> np.ndarray:
        """:func:`~gpom.core.geometry.beam_points` at the 11 sigma points ``[K, 11, 2]`` of
        planar beam points, in :meth:`sigma_points`' order (the centre; pose +, range +,
        bearing +; pose -, range -, bearing -), to the bit as the general transform makes them.

        A sigma point moves either the pose (6 of them, shared by a scan's points: their
        sensor positions once a scan) or one of the point's own two inputs (the range sigmas
        share the centre's direction), so a point needs 9 sines and cosines and no sigma
        points of its own, where the general transform builds 11 5-vectors a point.
        """
        _, _, spread = self.weights(5)
        step = spread * pose_root.swapaxes(-1, -2)  # [S, 3, 3], rows are the pose offsets
        poses = np.concatenate([pose[:, None], pose[:, None] + step, pose[:, None] - step], 1)
        c, s = np.cos(poses[..., 2]), np.sin(poses[..., 2])  # [S, 7]
        sx = poses[..., 0] + c * mount[:, None, 0] - s * mount[:, None, 1]  # the sensor [S, 7]
        sy = poses[..., 1] + s * mount[:, None, 0] + c * mount[:, None, 1]
        d_r, d_phi = spread * range_std, spread * bearing_std
        # the 7 poses' beams, then the bearing sigmas' (from the centre pose): [K, 9]
        heading = poses[sc, :, 2] + mount[sc, None, 2]  # [K, 7]
        angle = np.concatenate(
            [
                heading + bearings[:, None],
                heading[:, :1] + (bearings + d_phi)[:, None],
                heading[:, :1] + (bearings - d_phi)[:, None],
            ],
            axis=1,
        )
        ca, sa = np.cos(angle), np.sin(angle)
        rho = fraction * ranges
        # sigma point -> (its pose among the 7, its angle among the 9, its range)
        which = np.array([0, 1, 2, 3, 0, 0, 4, 5, 6, 0, 0])
        angle_of = np.array([0, 1, 2, 3, 0, 7, 4, 5, 6, 0, 8])
        reach = np.repeat(rho[:, None], 11, axis=1)
        reach[:, 4], reach[:, 9] = fraction * (ranges + d_r), fraction * (ranges - d_r)
        pts = np.empty((len(sc), 11, 2))
        pts[..., 0] = sx[sc][:, which] + reach * ca[:, angle_of]
        pts[..., 1] = sy[sc][:, which] + reach * sa[:, angle_of]
        return pts

    def _beam_sigma_points_3d(
        self,
        pose: np.ndarray,
        pose_root: np.ndarray,
        mount: np.ndarray,
        sc: np.ndarray,
        ranges: np.ndarray,
        angles: np.ndarray,
        range_std: np.ndarray,
        bearing_std: np.ndarray,
        fraction: np.ndarray,
    ) -> np.ndarray:
        """:func:`~gpom.core.geometry.beam_points` at the sigma points ``[K, 19, 3]`` of 3-D beam
        points (inputs as :meth:`transform_beam_points` takes them, for the points ``K`` of
        scans ``sc``), in :meth:`sigma_points`' order.

        The input's square root is block-diagonal (pose, range, azimuth, elevation), so a
        sigma point moves either the pose (12 of them, shared by every point of a scan) or
        one of the point's own three inputs. Each scan's 13 poses are rotated once, each
        point's direction 5 times, where the general transform takes 19 of each per point.
        """
        _, _, spread = self.weights(9)
        pts = np.empty((len(sc), 19, 3))
        step = spread * pose_root.swapaxes(-1, -2)  # [S, 6, 6], rows are the pose offsets
        exact = ~np.any(step != 0, axis=(1, 2))  # [S]: no pose sigma moves the pose
        r_mount = rotation_matrix(mount[:, 3:])  # [S, 3, 3]
        order = np.argsort(sc, kind="stable")
        bounds = np.flatnonzero(np.diff(sc[order])) + 1
        for rows in np.split(order, bounds):
            s = sc[rows[0]]
            poses = np.concatenate([pose[s][None], pose[s] + step[s], pose[s] - step[s]])
            rot, shift = rotation_matrix(poses[:, 3:]), poses[:, :3]  # [13, 3, 3], [13, 3]
            a, d_r, d_a = angles[rows], spread * range_std[rows], spread * bearing_std[rows]
            t = fraction[rows]
            # the beam's direction in the robot's frame: as measured, and at the 4 angle sigmas
            turned = np.stack(
                [a, a + d_a[:, None] * [1, 0], a + d_a[:, None] * [0, 1]]
                + [a - d_a[:, None] * [1, 0], a - d_a[:, None] * [0, 1]],
                axis=1,
            )  # [k, 5, 2]
            u = directions(turned) @ r_mount[s].T  # [k, 5, 3]
            r = t * ranges[rows]
            local = mount[s, :3] + r[:, None, None] * u  # [k, 5, 3]
            near = mount[s, :3] + (t * (ranges[rows] + d_r))[:, None] * u[:, 0]
            far = mount[s, :3] + (t * (ranges[rows] - d_r))[:, None] * u[:, 0]
            # sigma 0 and the 12 pose sigmas move the robot: rotate the measured point by each
            # (an exact pose's 12 are its own: one rotation serves, see transform_beam_points)
            used = 1 if exact[s] else 13
            moved = shift[None, :used] + np.einsum("pij,kj->kpi", rot[:used], local[:, 0])
            if used == 1:
                moved = np.broadcast_to(moved, (len(rows), 13, 3))
            at_mean = shift[0] + np.stack([near, *local[:, 1:3].swapaxes(0, 1)], 1) @ rot[0].T
            back = shift[0] + np.stack([far, *local[:, 3:5].swapaxes(0, 1)], 1) @ rot[0].T
            pts[rows, 0] = moved[:, 0]
            pts[rows, 1:7], pts[rows, 7:10] = moved[:, 1:7], at_mean
            pts[rows, 10:16], pts[rows, 16:19] = moved[:, 7:13], back
        return pts


def beam_jacobians(
    pose: np.ndarray,
    pose_cov: np.ndarray,
    mount: np.ndarray,
    ranges: np.ndarray,
    bearings: np.ndarray,
    scan: np.ndarray,
    fraction: np.ndarray | float = 1.0,
) -> np.ndarray:
    """Linear maps ``J_i [N, d, p]`` from a scan's pose error to its beam points' positions (what
    :func:`gpom.kernels.shared.joint_expected_gram` takes), by
    the statistical linearisation of the unscented transform at its pose sigma points (gpom's
    beam transform, :class:`~gpom.core.uncertainty.UnscentedTransform`: ``+-sqrt(n)`` standard
    deviations, ``n`` the transform's input length): ``J_i L = (f(pose + c L) - f(pose - c L))
    / 2c`` along each column of ``L``, ``L L^T = pose_cov``; directions outside ``L``'s range
    map to zero.

    Parameters
    ----------
    pose, pose_cov, mount : per scan, ``[S, p]``, ``[S, p, p]``, ``[S, p]``.
    ranges, bearings, scan : per point ``[N]`` (bearings ``[N, 2]`` in 3-D), as
        :meth:`~gpom.core.uncertainty.UnscentedTransform.transform_beam_points` takes them.
    fraction : the point's distance along its beam as a share of the range.
    """
    pose, mount = np.asarray(pose, dtype=float), np.asarray(mount, dtype=float)
    p = pose.shape[-1]
    n_in = p + (1 if p == 3 else 3)  # pose, range and bearing(s)
    c = np.sqrt(n_in)
    root = psd_sqrt(np.asarray(pose_cov, dtype=float))  # [S, p, p]
    pinv = np.linalg.pinv(root, rcond=1e-12)
    reach = np.asarray(fraction * np.asarray(ranges, dtype=float))
    cols = []
    for k in range(p):
        step = c * root[scan, :, k]
        plus = beam_points(pose[scan] + step, mount[scan], reach, bearings)
        minus = beam_points(pose[scan] - step, mount[scan], reach, bearings)
        cols.append((plus - minus) / (2.0 * c))
    JL = np.stack(cols, axis=-1)  # [N, d, p]
    return JL @ pinv[scan]
