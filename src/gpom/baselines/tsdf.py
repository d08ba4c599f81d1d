"""A truncated signed distance field as a baseline: Open3D's TSDF fusion (needs ``gpom[tsdf]``).

What 3-D users compare against: `Open3D <https://www.open3d.org>`_'s sparse voxel-block TSDF
(``open3d.t.geometry.VoxelBlockGrid``, attributes ``tsdf`` and ``weight``; Curless & Levoy's
running weighted average of the truncated distance, ``weight`` +1 per observation), read as an
occupancy map. Open3D integrates *depth images* through a pinhole camera only (it has no call
that takes rays with their sensor origin), so each scan goes in as a **cube map**:

* the scan's rays, in its sensor frame (mount on the pose mean), fall on the six faces of a
  cube around the sensor (each a 90-degree pinhole camera: ``+x`` looks along the sensor's x
  with image right ``-y`` and down ``-z``, as a depth camera back-projected into the sensor frame
  lies, so a depth camera's rays land on a regular pixel grid); every ray writes its z-depth
  (range times the cosine to the face's axis) into the pixel its direction falls in, the
  nearest kept when two share one; pixels no ray reached stay 0 (Open3D skips them);
* the face's pixels are as wide as the scan's rays are apart at the face's centre (the median
  angle from a ray to its nearest neighbour), so every ray keeps a pixel of its own;
* a face goes in with one ``VoxelBlockGrid.integrate`` on the voxel blocks its rays cross from
  the sensor to ``sdf_trunc`` behind their hit (Open3D's own allocation,
  ``compute_unique_block_coordinates``, takes only the blocks near the surface: free space away
  from it would stay unknown);
* Open3D then, for every voxel of those blocks that projects onto a pixel with a depth ``D``,
  takes the projective distance ``sdf = D - z`` (``z`` the voxel's depth along the face's
  axis), skips it below ``-sdf_trunc`` (unknown behind the surface) and averages
  ``min(1, sdf / sdf_trunc)`` into the voxel.

No-return readings (``inf`` or ``>= max_range``) and invalid ones are dropped, as Open3D drops
zero depth: a TSDF learns nothing from a beam without an end. Open3D's voxels are samples at
``index * resolution``; a query is answered by the nearest sample (the voxel centred on it).

Occupancy from the field: ``P(occupied) = 1 - sigmoid((sdf - resolution / 2) / (resolution /
4))`` with ``sdf = tsdf * sdf_trunc`` the voxel's fused distance, and 0.5 where its weight is 0
(never observed: no block, no ray's pixel, or more than ``sdf_trunc`` behind every surface). The
0.5 crossing is half a voxel in front of the surface, where the voxel centred on the sample stops
holding it: a voxel the surface passes through, or one behind it within the truncation, reads
occupied (0.88 at ``sdf = 0``, 0.98 half a voxel behind), one a voxel in front free (0.12), two
voxels in front 0.0025. The scale is the voxel, not the truncation: the field says where the
surface is to about a voxel whatever band it was fused over, and ``sdf_trunc`` then only sets how
far behind a surface space counts as seen (and how far in front distances are told apart). The
weight only tells seen from unseen (Open3D's own surface extraction keeps any voxel of weight >
0).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from gpom.core.geometry import beam_points, directions, rotation_matrix
from gpom.core.scan import Scan
from gpom.errors import GpomError, InputError, NotFittedError

__all__ = ["TSDF_MISSING", "TSDFBaseline", "TSDFMissingError", "import_open3d"]

logger = logging.getLogger(__name__)

TSDF_MISSING = "TSDF baseline needs the optional extra: pip install 'gpom[tsdf]'"

#: Voxels a side of an Open3D voxel block (its default).
BLOCK_RESOLUTION = 16
#: The widest cube-map face [pixels]: rays closer than 2 / MAX_FACE_PIXELS rad share pixels.
MAX_FACE_PIXELS = 2048

# The six faces: camera axes (x right, y down, z forward) as columns, in the sensor frame.
_FACES = tuple(
    np.column_stack(axes).astype(float)
    for axes in (
        ((0, -1, 0), (0, 0, -1), (1, 0, 0)),  # +x: a depth camera's frame
        ((0, 1, 0), (0, 0, -1), (-1, 0, 0)),  # -x
        ((1, 0, 0), (0, 0, -1), (0, 1, 0)),  # +y
        ((-1, 0, 0), (0, 0, -1), (0, -1, 0)),  # -y
        ((0, -1, 0), (1, 0, 0), (0, 0, 1)),  # +z
        ((0, -1, 0), (-1, 0, 0), (0, 0, -1)),  # -z
    )
)


class TSDFMissingError(GpomError, ImportError):
    """The optional ``open3d-cpu`` (or ``open3d``) package is not installed."""


def import_open3d() -> Any:
    try:
        import open3d
    except ImportError as exc:  # also a wheel whose shared libraries are missing
        raise TSDFMissingError(f"{TSDF_MISSING} ({exc})") from exc
    return open3d


class TSDFBaseline:
    """Open3D TSDF fusion of 3-D scans, read as occupancy; see the module notes.

    Same interface as the other baselines: ``fit(scans, bounds=None)``, then
    ``predict_proba(points [M, 3]) -> [M]`` (0.5 where no voxel was observed).

    Parameters
    ----------
    resolution : voxel size [m] (Open3D's ``voxel_size``).
    sdf_trunc : truncation distance [m]; default ``4 * resolution``. Open3D takes it as
        ``trunc_voxel_multiplier = sdf_trunc / resolution``.
    block_resolution : voxels a side of a voxel block (Open3D's default 16).

    Attributes (after ``fit``)
    --------------------------
    grid_ : the ``open3d.t.geometry.VoxelBlockGrid``.
    sdf_trunc_ : the truncation used [m].
    bounds_ : ``(x0, y0, z0, x1, y1, z1)`` given to ``fit`` (0.5 outside), or None.
    n_scans_, n_beams_, n_hits_, n_integrated_ : beams seen, hits among them, and hits that
        kept a pixel of their own (the rest shared one with a nearer hit).
    n_blocks_ : voxel blocks allocated.
    """

    def __init__(
        self,
        resolution: float = 0.1,
        sdf_trunc: float | None = None,
        block_resolution: int = BLOCK_RESOLUTION,
    ) -> None:
        self.resolution = resolution
        self.sdf_trunc = sdf_trunc
        self.block_resolution = block_resolution

    # ------------------------------------------------------------------ fitting
    def _check_params(self) -> tuple[float, float, int]:
        res = float(self.resolution)
        if not (np.isfinite(res) and res > 0):
            raise InputError(f"TSDFBaseline.resolution: must be finite and > 0, got {res}")
        trunc = 4.0 * res if self.sdf_trunc is None else float(self.sdf_trunc)
        if not (np.isfinite(trunc) and trunc >= res):
            raise InputError(
                f"TSDFBaseline.sdf_trunc: must be finite and >= resolution ({res}), got {trunc}"
            )
        block = int(self.block_resolution)
        if block != self.block_resolution or block < 1:
            raise InputError(
                f"TSDFBaseline.block_resolution: must be a positive integer, "
                f"got {self.block_resolution}"
            )
        return res, trunc, block

    def fit(self, scans: Sequence[Scan], bounds: tuple[float, ...] | None = None) -> TSDFBaseline:
        """Fuse ``scans`` (3-D; their pose means) into a fresh voxel-block grid, each as a cube
        map of depth images.

        Parameters
        ----------
        scans : the 3-D scans.
        bounds : ``(x0, y0, z0, x1, y1, z1)``: predictions outside are 0.5 (whole scans are
            fused). Default: none.

        Returns
        -------
        self
        """
        o3d = import_open3d()
        o3c = o3d.core
        res, trunc, block = self._check_params()
        scans = list(scans)
        if not scans:
            raise InputError("scans: need at least one scan")
        for i, scan in enumerate(scans):
            if not isinstance(scan, Scan):
                raise InputError(f"scans[{i}]: expected a Scan, got {type(scan).__name__}")
            if scan.dim != 3:
                raise InputError(
                    f"scans[{i}]: the TSDF baseline takes 3-D scans (a 6-entry pose), got a "
                    f"{scan.dim}-D scan"
                )
        if bounds is not None:
            b = tuple(float(v) for v in bounds)
            if len(b) != 6 or not (np.isfinite(b).all() and all(b[3 + k] > b[k] for k in range(3))):
                raise InputError(f"bounds: need finite x0 < x1, y0 < y1 and z0 < z1, got {bounds}")
            bounds = b

        device = o3c.Device("CPU:0")
        grid = o3d.t.geometry.VoxelBlockGrid(
            ("tsdf", "weight"),
            (o3c.float32, o3c.float32),
            ((1,), (1,)),
            res,
            block,
            1000,
            device,
        )
        n_beams = n_hits = n_integrated = 0
        for scan in scans:
            hit = scan.hit_mask()
            n_beams += scan.n_beams
            n_hits += int(hit.sum())
            if not hit.any():
                continue
            origin = beam_points(scan.pose, scan.mount, 0.0, np.zeros((1, 2)))[0]
            rot = rotation_matrix(scan.pose[3:]) @ rotation_matrix(scan.mount[3:])  # sensor->world
            ranges = scan.ranges[hit]
            local = directions(scan.bearings[hit])  # unit rays in the sensor frame
            width = _face_pixels(local)
            focal = centre = 0.5 * width  # Open3D reads pixel floor(u): [i, i + 1)
            intrinsic = o3c.Tensor(
                np.array([[focal, 0, centre], [0, focal, centre], [0, 0, 1]], dtype=np.float64)
            )
            face_of = _face_index(local)
            for k in np.unique(face_of):
                on = face_of == k
                cam = local[on] @ _FACES[k]  # camera-frame directions, z > 0
                depth = ranges[on] * cam[:, 2]
                u = np.clip(np.floor(focal * cam[:, 0] / cam[:, 2] + centre), 0, width - 1)
                v = np.clip(np.floor(focal * cam[:, 1] / cam[:, 2] + centre), 0, width - 1)
                pixel = (v * width + u).astype(np.int64)
                image = np.full(width * width, np.inf)
                np.minimum.at(image, pixel, depth)  # the nearest hit of a pixel kept
                n_integrated += int(np.unique(pixel).size)
                image[~np.isfinite(image)] = 0.0
                image = image.reshape(width, width).astype(np.float32)
                # world -> camera: R_cw = (R_ws C)^T, t = -R_cw origin
                r_wc = rot @ _FACES[k]
                extrinsic = np.eye(4)
                extrinsic[:3, :3] = r_wc.T
                extrinsic[:3, 3] = -r_wc.T @ origin
                coords = _ray_blocks(origin, (local[on] @ rot.T), ranges[on] + trunc, res, block)
                keys = o3c.Tensor(coords.astype(np.int32), device=device)
                grid.hashmap().activate(keys)
                grid.integrate(
                    keys,
                    o3d.t.geometry.Image(o3c.Tensor(image, device=device)),
                    intrinsic,
                    o3c.Tensor(extrinsic),
                    1.0,
                    float(depth.max()) + 2.0 * trunc + 1.0,
                    trunc / res,
                )
        self.grid_ = grid
        self.sdf_trunc_ = trunc
        self.bounds_ = bounds
        self.n_scans_ = len(scans)
        self.n_beams_ = n_beams
        self.n_hits_ = n_hits
        self.n_integrated_ = n_integrated
        self.n_blocks_ = int(grid.hashmap().size())
        logger.debug(
            "TSDF at %.3g m (trunc %.3g m) from %d scans: %d blocks",
            res,
            trunc,
            len(scans),
            self.n_blocks_,
        )
        return self

    # ------------------------------------------------------------------ prediction
    def field(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The fused signed distance [m] (``tsdf * sdf_trunc``; NaN where unseen) and weight
        (0: unseen) of the voxel sample nearest each of ``points [M, 3]``."""
        if not hasattr(self, "grid_"):
            raise NotFittedError("TSDFBaseline: call fit(scans) first")
        o3c = import_open3d().core
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InputError(f"points: expected shape [M, 3], got {pts.shape}")
        res, block = float(self.resolution), int(self.block_resolution)
        sdf, weight = np.full(len(pts), np.nan), np.zeros(len(pts))
        with np.errstate(invalid="ignore"):
            inside = np.isfinite(pts).all(axis=1) & (np.abs(pts) < 2.0**30 * res).all(axis=1)
            if self.bounds_ is not None:
                b = np.asarray(self.bounds_)
                inside &= ((pts >= b[:3]) & (pts < b[3:])).all(axis=1)
        if not inside.any():
            return sdf, weight
        index = np.rint(pts[inside] / res).astype(np.int64)
        blocks = np.floor_divide(index, block)
        local = index - blocks * block
        keys, inverse = np.unique(blocks, axis=0, return_inverse=True)
        buf, found = self.grid_.hashmap().find(o3c.Tensor(keys.astype(np.int32)))
        buf, found = buf.numpy().astype(np.int64).ravel(), found.numpy().astype(bool).ravel()
        inverse = inverse.ravel()
        known = found[inverse]
        # an attribute is [capacity, z, y, x, 1]: voxel (x, y, z) of a block at x + B (y + B z)
        flat = (
            buf[inverse] * block**3 + (local[:, 2] * block + local[:, 1]) * block + local[:, 0]
        )[known]
        tsdf = self.grid_.attribute("tsdf").numpy().reshape(-1)[flat]
        w = self.grid_.attribute("weight").numpy().reshape(-1)[flat]
        seen = np.flatnonzero(inside)[known]
        weight[seen] = w
        sdf[seen] = np.where(w > 0, tsdf * self.sdf_trunc_, np.nan)
        return sdf, weight

    def predict_proba(self, points: np.ndarray) -> np.ndarray:
        """Occupancy probability ``[M]`` at ``points [M, 3]``: ``1 - sigmoid((sdf - res / 2) /
        (res / 4))`` (module notes), 0.5 where no voxel was observed and outside ``bounds_``."""
        sdf, weight = self.field(points)
        res = float(self.resolution)
        with np.errstate(invalid="ignore", over="ignore"):
            p = 0.5 * (1.0 - np.tanh((sdf - 0.5 * res) / (0.5 * res)))
        return np.where(weight > 0, p, 0.5)


def _face_index(local: np.ndarray) -> np.ndarray:
    """The cube face (0..5: +x, -x, +y, -y, +z, -z) each unit ray ``[n, 3]`` falls on."""
    axis = np.argmax(np.abs(local), axis=1)
    negative = local[np.arange(len(local)), axis] < 0
    return 2 * axis + negative


def _face_pixels(local: np.ndarray) -> int:
    """A cube face's width [pixels]: its centre pixel as wide as the rays ``[n, 3]`` are apart
    (the median angle to the nearest other ray), at most :data:`MAX_FACE_PIXELS`."""
    if len(local) < 2:
        return 1
    gap, _ = cKDTree(local).query(local, k=2)
    angle = float(np.median(gap[:, 1]))  # chord ~ angle for close rays
    if not angle > 0:
        return MAX_FACE_PIXELS
    return int(np.clip(np.ceil(2.0 / angle), 1, MAX_FACE_PIXELS))


def _ray_blocks(
    origin: np.ndarray, unit: np.ndarray, length: np.ndarray, res: float, block: int
) -> np.ndarray:
    """The voxel blocks ``[K, 3]`` holding the voxel samples nearest the points every voxel
    along each ray ``origin + t unit`` (world ``unit [n, 3]``), ``0 <= t <= length [n]``."""
    n = np.floor(length / res).astype(np.int64) + 2  # 0, res, ..., and the end
    ray = np.repeat(np.arange(len(length)), n)
    step = np.arange(ray.size) - np.repeat(np.cumsum(n) - n, n)
    t = np.minimum(step * res, length[ray])
    index = np.rint((origin + unit[ray] * t[:, None]) / res).astype(np.int64)
    return np.unique(np.floor_divide(index, block), axis=0)
