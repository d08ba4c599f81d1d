"""A map as a recording for the Rerun viewer (``rerun-sdk``, ``pip install 'gpom[rerun]'``).

``map.rrd`` (open it with ``rerun map.rrd``) holds, in one 3-D scene (a 2-D map at height 0):

* ``world/map/occupied``: the occupied cells or voxels as boxes coloured by their probability,
  and ``world/map/occupied_variance`` the same boxes coloured by the latent variance (toggle
  one or the other in the viewer);
* ``world/map/unsure``: the unsure cells or voxels' centres (of a block map, its stored
  voxels'), coloured by variance;
* ``world/trajectory``: the path, and ``world/pose_uncertainty`` ellipsoids of two standard
  deviations of the position at every ``k``-th pose (at most :data:`MAX_ELLIPSOIDS`);
* ``world/scans``: each fitted scan's hits (the model's training hits), on the ``scan``
  timeline, so that scrubbing it shows the map's evidence arrive;
* a 2-D map's ``map/probability``, ``map/variance`` and ``map/classes`` as images (north up);
* ``gpom replay``'s snapshots: ``map/growth``, the map's probability as it grew, and
  ``world/robot``, where the robot was, on the ``log_time`` timeline.

A semantic map goes into ``semantic.rrd`` (:func:`write_semantic_recording`), a recording of the
same id, so that ``rerun map.rrd semantic.rrd`` shows both as one scene: a layer per class,
``world/semantic/<id>_<name>`` (the name's characters other than letters, digits, ``-``, ``.``
as ``_``), its cells or voxels as boxes in the class's colour (toggle each
in the viewer), and ``world/semantic_probability/<id>_<name>`` the same boxes coloured by the
class's probability; a 2-D map's ``map/semantic`` (the label raster in the classes' colours) and
``map/p_<id>`` (each class's probability) as images.

Colours: probability and variance through a fixed viridis-like ramp, variance from 0 to the
largest in the map. The file is written whole, then moved into place.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gpom.core.grid import BlockGrid, OccupancyGrid
from gpom.errors import GpomError
from gpom.utils.files import atomic_path

if TYPE_CHECKING:
    from gpom.core.grid import Frame

__all__ = ["MAX_ELLIPSOIDS", "colour_ramp", "write_recording", "write_semantic_recording"]

#: The most pose-uncertainty ellipsoids a recording holds (every k-th pose beyond that).
MAX_ELLIPSOIDS = 500

_RAMP = np.array(  # viridis at 0, 1/4, 1/2, 3/4, 1
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=float
)
_CLASS_COLOURS = np.array([[255, 255, 255], [0, 0, 0], [150, 150, 150]], dtype=np.uint8)


def colour_ramp(values: np.ndarray, top: float = 1.0) -> np.ndarray:
    """RGB ``[..., 3]`` (uint8) of ``values`` in ``[0, top]`` on a viridis-like ramp."""
    t = np.clip(np.asarray(values, dtype=float) / (top if top > 0 else 1.0), 0.0, 1.0)
    x = t * (len(_RAMP) - 1)
    i = np.minimum(x.astype(int), len(_RAMP) - 2)
    f = (x - i)[..., None]
    return np.round(_RAMP[i] * (1 - f) + _RAMP[i + 1] * f).astype(np.uint8)


def _import_rerun():
    try:
        import rerun as rr
    except ImportError as err:
        raise GpomError("the rerun output needs rerun-sdk: pip install 'gpom[rerun]'") from err
    return rr


def _xyz(points: np.ndarray) -> np.ndarray:
    """Points ``[N, 2 or 3]`` as ``[N, 3]`` (a plane at height 0)."""
    points = np.asarray(points, dtype=float)
    return points if points.shape[1] == 3 else np.column_stack([points, np.zeros(len(points))])


def _ellipsoids(positions: np.ndarray, covs: np.ndarray):
    """Half sizes (two standard deviations) and rotations (quaternions x, y, z, w) of the
    position covariances ``[N, d, d]``."""
    from scipy.spatial.transform import Rotation

    d = covs.shape[-1]
    full = np.zeros((len(covs), 3, 3))
    full[:, :d, :d] = covs
    if d == 2:
        full[:, 2, 2] = 1e-6
    lam, V = np.linalg.eigh(full)
    V[np.linalg.det(V) < 0, :, 0] *= -1  # proper rotations
    return 2.0 * np.sqrt(np.clip(lam, 1e-12, None)), Rotation.from_matrix(V).as_quat()


def write_recording(
    path: str | Path,
    grid: OccupancyGrid | BlockGrid,
    *,
    trajectory: np.ndarray | None = None,
    position_covs: np.ndarray | None = None,
    hits: np.ndarray | None = None,
    hit_scans: np.ndarray | None = None,
    frames: Sequence[Frame] = (),
    title: str | None = None,
) -> Path:
    """Write ``grid`` (and the run's ``trajectory [M, d]`` with its ``position_covs [M, d, d]``,
    the training ``hits [N, d]`` of scans ``hit_scans [N]``, and a replay's snapshot
    ``frames``) as a Rerun recording at ``path`` (see the module notes)."""
    rr = _import_rerun()
    path = Path(path)
    half = np.full(3, 0.5 * grid.resolution)
    if grid.dim == 2:
        half[2] = 0.05 * grid.resolution
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream("gpom", recording_id=title or path.stem)
        rec.save(str(tmp))
        centres, probability, variance = grid.voxels((1,))
        centres = _xyz(centres)
        top = grid.max_variance
        for name, colours in (
            ("occupied", colour_ramp(probability)),
            ("occupied_variance", colour_ramp(variance, top)),
        ):
            rec.log(
                f"world/map/{name}",
                rr.Boxes3D(
                    centers=centres,
                    half_sizes=np.tile(half, (len(centres), 1)),
                    colors=colours,
                    fill_mode=rr.components.FillMode.Solid,
                ),
                static=True,
            )
        unsure, _, unsure_variance = grid.voxels((2,))
        rec.log(
            "world/map/unsure",
            rr.Points3D(
                _xyz(unsure),
                colors=colour_ramp(unsure_variance, top),
                radii=0.25 * grid.resolution,
            ),
            static=True,
        )
        if grid.dim == 2:
            for name, image in (
                ("probability", colour_ramp(grid.probability)),
                ("variance", colour_ramp(grid.variance, top)),
                ("classes", _CLASS_COLOURS[grid.classes]),
            ):
                rec.log(f"map/{name}", rr.Image(image[::-1]), static=True)  # row 0 at the top
        if trajectory is not None and len(trajectory):
            path_xyz = _xyz(trajectory)
            rec.log("world/trajectory", rr.LineStrips3D([path_xyz]), static=True)
            if position_covs is not None and len(position_covs) == len(trajectory):
                every = max(1, -(-len(trajectory) // MAX_ELLIPSOIDS))
                sizes, quats = _ellipsoids(path_xyz[::every], np.asarray(position_covs)[::every])
                rec.log(
                    "world/pose_uncertainty",
                    rr.Ellipsoids3D(
                        centers=path_xyz[::every],
                        half_sizes=sizes,
                        quaternions=quats,
                        fill_mode=rr.components.FillMode.MajorWireframe,
                    ),
                    static=True,
                )
        if hits is not None and len(hits):
            hits, hit_scans = _xyz(hits), np.asarray(hit_scans)
            order = np.argsort(hit_scans, kind="stable")
            scans, starts = np.unique(hit_scans[order], return_index=True)
            for k, rows in zip(scans, np.split(order, starts[1:]), strict=True):
                rec.set_time("scan", sequence=int(k))
                rec.log("world/scans", rr.Points3D(hits[rows], radii=0.2 * grid.resolution))
        for frame in frames:
            rec.set_time("log_time", duration=float(frame.t))
            rec.log("map/growth", rr.Image(colour_ramp(frame.image / 255.0)[::-1]))
            if trajectory is not None and 0 < frame.scans <= len(trajectory):
                where = _xyz(np.asarray(trajectory)[frame.scans - 1 : frame.scans])
                rec.log("world/robot", rr.Points3D(where, radii=4 * grid.resolution))
        rec.flush()
        rec.disconnect()
    return path


def write_semantic_recording(path: str | Path, raster, *, title: str | None = None) -> Path:
    """Write a semantic map (:class:`gpom.io.semantic.SemanticRaster`; a block map's as its
    dense raster) as a Rerun recording at ``path``, a layer per class (see the module notes).
    ``title`` is the recording's id: give the one of the map's ``map.rrd`` (its ``title``) and
    the viewer shows both files as one scene."""
    rr = _import_rerun()
    path = Path(path)
    to_dense = getattr(raster, "to_dense", None)
    raster = to_dense() if to_dense is not None else raster
    dim = len(raster.shape)
    half = np.full(3, 0.5 * raster.resolution)
    if dim == 2:
        half[2] = 0.05 * raster.resolution
    centres, codes, proba = raster.labelled_voxels()
    centres = _xyz(centres) if len(centres) else np.zeros((0, 3))
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream("gpom", recording_id=title or "map")
        rec.save(str(tmp))
        for k, (cid, name) in enumerate(zip(raster.class_ids, raster.class_names, strict=True)):
            rows = np.flatnonzero(codes == k + 1)
            layer = f"{int(cid)}_" + re.sub(r"[^A-Za-z0-9_.-]+", "_", str(name))
            boxes = dict(
                centers=centres[rows],
                half_sizes=np.tile(half, (len(rows), 1)),
                fill_mode=rr.components.FillMode.Solid,
            )
            colour = np.tile(np.asarray(raster.colors[k], dtype=np.uint8), (len(rows), 1))
            rec.log(f"world/semantic/{layer}", rr.Boxes3D(colors=colour, **boxes), static=True)
            rec.log(
                f"world/semantic_probability/{layer}",
                rr.Boxes3D(colors=colour_ramp(proba[k + 1, rows]), **boxes),
                static=True,
            )
        if dim == 2:
            rec.log("map/semantic", rr.Image(raster.rgb()[::-1]), static=True)
            for k, cid in enumerate(raster.class_ids):
                image = colour_ramp(raster.proba[k + 1])[::-1]
                rec.log(f"map/p_{int(cid)}", rr.Image(image), static=True)
        rec.flush()
        rec.disconnect()
    return path
