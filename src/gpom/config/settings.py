"""The settings of ``gpom map`` (:class:`MapConfig`) and ``gpom query`` (:class:`QueryConfig`):
dataclasses whose fields carry their help, check, choices and command-line flag (:func:`doc`).
The defaults of :class:`ModelSettings` are those of :class:`gpom.core.mapper.GPOccupancyMap`."""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from typing import Any

from gpom.core.held_out import HOLD_OUT_PROTOCOLS
from gpom.poses import POSE_COVARIANCES, POSES

__all__ = [
    "EXECUTORS",
    "KERNELS",
    "OUTPUTS",
    "POSES",
    "SEMANTIC",
    "MapConfig",
    "ModelSettings",
    "OdometryNoise",
    "QueryConfig",
    "Region",
    "SensorSettings",
    "doc",
]

Region = tuple[float, ...]
"""``(x0, y0, x1, y1)``, or ``(x0, y0, z0, x1, y1, z1)`` for a 3-D map."""
OUTPUTS = ("map_server", "npz", "geotiff", "figures", "ply", "octomap", "mesh", "rerun")
"""What ``outputs`` may list: map_server YAML + PGM, arrays (.npz), GeoTIFF rasters, PNG figures
(2-D maps); arrays, figures (slices), occupied voxels as PLY, OctoMap .ot/.bt and the surface
mesh (mesh.ply, mesh.png) (3-D maps); a Rerun recording, map.rrd (either, only when listed)."""


# -- checks: each returns a complaint or None ------------------------------------------------------
def _positive(v):
    return None if v is None or v > 0 else "must be > 0"


def _non_negative(v):
    return None if v is None or v >= 0 else "must be >= 0"


def _at_least(n):
    def check(v):
        return None if v is None or v >= n else f"must be >= {n}"

    return check


def _hold_out(v):
    return None if v == 0 or v >= 2 else "must be 0 (off) or >= 2 (every N-th scan held out)"


def _fraction(v):
    return None if 0 < v <= 1 else "must be in (0, 1]"


def _region(v):
    if v is None:
        return None
    if len(v) not in (4, 6):
        return "need 4 numbers x0,y0,x1,y1 (or 6 in 3-D: x0,y0,z0,x1,y1,z1)"
    d = len(v) // 2
    if all(v[d + k] > v[k] for k in range(d)):
        return None
    return "need x0 < x1 and y0 < y1" + (" and z0 < z1" if d == 3 else "")


def _thresholds(v):
    if v is None:
        return None
    free, occ = v
    return None if 0.0 <= free < occ <= 1.0 else "need 0 <= free < occupied <= 1"


def _outputs(v):
    if v is None:
        return None
    if any(o not in OUTPUTS for o in v):
        return f"each must be one of {', '.join(OUTPUTS)}"
    return None if v else "must name at least one output"


def _positive_list(v):
    return None if all(d > 0 for d in v) else "every value must be > 0"


def doc(
    help: str = "",
    *,
    check=None,
    choices: tuple[str, ...] | None = None,
    flag: str | None = None,
    path: bool = False,
    command_line: bool = False,
) -> dict[str, Any]:
    """A setting's field metadata: its help, check, choices, command-line flag, whether it
    is a path (taken relative to the configuration file that gives it), and whether it may
    only be given on the command line (never read from nor written to a configuration file:
    a file from someone else must not switch it on)."""
    return {
        "help": help,
        "check": check,
        "choices": choices,
        "flag": flag,
        "path": path,
        "command_line": command_line,
    }


# -- the settings ----------------------------------------------------------------------------------
@dataclass
class SensorSettings:
    """Overrides of the log's sensor model (``None``: what the log says)."""

    range_std: float | None = field(
        default=None,
        metadata=doc("range noise std [m]", check=_non_negative, flag="--sensor range_std=V"),
    )
    bearing_std: float | None = field(
        default=None,
        metadata=doc("bearing noise std [rad]", check=_non_negative, flag="--sensor bearing_std=V"),
    )
    max_range: float | None = field(
        default=None,
        metadata=doc(
            "readings at or beyond it are no-hit [m]", check=_positive, flag="--sensor max_range=V"
        ),
    )
    min_range: float | None = field(
        default=None,
        metadata=doc(
            "readings below it are invalid [m]", check=_non_negative, flag="--sensor min_range=V"
        ),
    )
    no_return_range: float | None = field(
        default=None,
        metadata=doc(
            "a no-return reading is free space up to this range [m] (the log readers: "
            "gpom.io.log.NO_RETURN_RANGE)",
            check=_non_negative,
            flag="--sensor no_return_range=V",
        ),
    )


@dataclass
class OdometryNoise:
    """Dead-reckoning noise of ``poses: odometry`` for logs without odometry noise (CARMEN, ROS;
    a g2o log's edges carry their own), as in :func:`gpom.poses.proportional_covs`."""

    trans: float = field(
        default=0.05, metadata=doc("translation std per metre travelled [m/m]", check=_non_negative)
    )
    rot: float = field(
        default=0.05, metadata=doc("rotation std per radian turned [rad/rad]", check=_non_negative)
    )
    rot_per_m: float = field(
        default=0.01, metadata=doc("rotation std per metre travelled [rad/m]", check=_non_negative)
    )


KERNELS = ("neural_network", "squared_exponential")


def _mapper_defaults() -> dict[str, Any]:
    from gpom.core.mapper import GPOccupancyMap

    params = inspect.signature(GPOccupancyMap.__init__).parameters
    return {k: p.default for k, p in params.items() if p.default is not p.empty}


_MAPPER = _mapper_defaults()


@dataclass
class ModelSettings:
    """Keywords of :class:`gpom.core.mapper.GPOccupancyMap`; the defaults are read from its
    signature, so they are the estimator's own."""

    kernel: str = field(
        default="neural_network", metadata=doc("covariance function", choices=KERNELS)
    )
    noise: float = field(
        default=_MAPPER["noise"],
        metadata=doc("observation noise std (start of its search)", check=_positive),
    )
    optimize: bool = field(
        default=_MAPPER["optimize"], metadata=doc("learn the hyperparameters (marginal likelihood)")
    )
    n_restarts: int = field(
        default=_MAPPER["n_restarts"],
        metadata=doc("extra random starts of the optimiser", check=_at_least(0)),
    )
    fit_region: Region | None = field(
        default=_MAPPER["fit_region"],
        metadata=doc(
            "x0,y0,x1,y1 of the hyperparameter region (default: the densest)", check=_region
        ),
    )
    n_fit_regions: int = field(
        default=_MAPPER["n_fit_regions"],
        metadata=doc("dense regions the hyperparameters are fitted on", check=_at_least(1)),
    )
    quadrature_points: int = field(
        default=_MAPPER["quadrature_points"],
        metadata=doc(
            "fewest Gauss-Hermite nodes per axis of a spread input (more for wider spreads)",
            check=_at_least(1),
        ),
    )
    free_spacing: float = field(
        default=_MAPPER["free_spacing"],
        metadata=doc("free samples along each beam every [m]", check=_positive),
    )
    free_offset: float = field(
        default=_MAPPER["free_offset"],
        metadata=doc("first free sample short of the hit [m]", check=_non_negative),
    )
    near_hit_offsets: list[float] = field(
        default_factory=lambda: list(_MAPPER["near_hit_offsets"]),
        metadata=doc("extra free samples this far short of each hit [m]", check=_positive_list),
    )
    free_noise_margin: float = field(
        default=_MAPPER["free_noise_margin"],
        metadata=doc(
            "no free sample closer to a hit than this many range noise stds", check=_non_negative
        ),
    )
    free_far: float | None = field(
        default=_MAPPER["free_far"],
        metadata=doc(
            "past this distance from a 3-D beam's end free samples thin out, their spacing "
            "growing with the distance (empty: free_spacing all along; planar beams always) [m]",
            check=_positive,
        ),
    )
    merge_resolution: float | None = field(
        default=_MAPPER["merge_resolution"],
        metadata=doc(
            "merge each class's points per cell of this size into one that counts them [m]",
            check=_positive,
        ),
    )
    free_merge_resolution: float | None = field(
        default=_MAPPER["free_merge_resolution"],
        metadata=doc(
            "free points merge per cell of this size, a multiple of merge_resolution "
            "(empty: the same) [m]",
            check=_positive,
        ),
    )
    tile_size: float = field(
        default=_MAPPER["tile_size"],
        metadata=doc("side of an inference tile [m]", check=_positive, flag="--tile-size"),
    )
    margin: float = field(
        default=_MAPPER["margin"],
        metadata=doc("training data margin around a tile [m]", check=_non_negative),
    )
    max_points: int = field(
        default=_MAPPER["max_points"],
        metadata=doc("training points per tile at most", check=_at_least(2), flag="--max-points"),
    )
    split_points: int | None = field(
        default=_MAPPER["split_points"],
        metadata=doc(
            "a tile whose window holds more training points than this is split in four "
            "(null: never)",
            check=_at_least(2),
            flag="--split-points",
        ),
    )
    min_tile_size: float = field(
        default=_MAPPER["min_tile_size"],
        metadata=doc("smallest side a tile is split to [m]", check=_positive),
    )
    recalibrate: bool = field(
        default=_MAPPER["recalibrate"],
        metadata=doc("map the probit's probability by a beta calibration (docs/dense.md)"),
    )
    fit_points: int = field(
        default=_MAPPER["fit_points"],
        metadata=doc(
            "points of each fit region for the hyperparameters at most", check=_at_least(2)
        ),
    )
    max_hit_fraction: float = field(
        default=_MAPPER["max_hit_fraction"],
        metadata=doc("share of hits in a tile's points at most", check=_fraction),
    )
    seed: int = field(
        default=_MAPPER["random_state"], metadata=doc("seed of every random choice", flag="--seed")
    )
    refresh_every: int | None = field(
        default=_MAPPER["refresh_every"],
        metadata=doc(
            "when a model is continued (--prior): relearn the hyperparameters (warm-started) "
            "and the PLSC (on new scans, held out) after every this many (null: keep the fit's)",
            check=_at_least(1),
        ),
    )
    tile_cache: int = field(
        default=_MAPPER["tile_cache"],
        metadata=doc("fitted tile GPs kept between queries (0: none)", check=_at_least(0)),
    )

    def mapper_kwargs(self) -> dict[str, Any]:
        """Keywords for :class:`~gpom.core.mapper.GPOccupancyMap`."""
        from gpom.core.mapper import default_kernel
        from gpom.kernels import SquaredExponentialKernel

        kernel = {  # the estimator's own: the NN kernel with its bias fixed (default_kernel)
            "neural_network": default_kernel,
            "squared_exponential": SquaredExponentialKernel,
        }
        return dict(
            kernel=kernel[self.kernel](),
            noise=self.noise,
            optimize=self.optimize,
            n_restarts=self.n_restarts,
            fit_region=None if self.fit_region is None else tuple(self.fit_region),
            n_fit_regions=self.n_fit_regions,
            quadrature_points=self.quadrature_points,
            free_spacing=self.free_spacing,
            free_offset=self.free_offset,
            near_hit_offsets=tuple(self.near_hit_offsets),
            free_noise_margin=self.free_noise_margin,
            free_far=self.free_far,
            merge_resolution=self.merge_resolution,
            free_merge_resolution=self.free_merge_resolution,
            tile_size=self.tile_size,
            margin=self.margin,
            max_points=self.max_points,
            split_points=self.split_points,
            min_tile_size=self.min_tile_size,
            recalibrate=self.recalibrate,
            max_hit_fraction=self.max_hit_fraction,
            fit_points=self.fit_points,
            random_state=self.seed,
            refresh_every=self.refresh_every,
            tile_cache=self.tile_cache,
        )


EXECUTORS = ("auto", "serial", "process", "dask")
SEMANTIC = ("auto", "on", "off")
"""What ``semantic`` may be: a semantic map when the log's scans carry labels, always, never."""


# -- how a map is computed: the same settings in gpom map and gpom query ---------------------------
def _workers(help: str):
    return field(
        default=None,
        metadata=doc(f"{help} (default: all cores)", check=_at_least(1), flag="--workers"),
    )


def _executor():
    return field(
        default="auto",
        metadata=doc(
            "serial, process or dask (auto: dask when a scheduler is given, else process when "
            "workers > 1)",
            choices=EXECUTORS,
            flag="--executor",
        ),
    )


def _scheduler():
    return field(
        default=None,
        metadata=doc(
            "Dask scheduler address for executor dask "
            "(default: a local cluster of `workers` processes)",
            flag="--scheduler",
        ),
    )


def _allow_pickle():
    return field(
        default=False,
        metadata=doc(
            "also read a pickled model file (model.pkl) of an earlier gpom: unpickling runs "
            "code from the file, so only for files you trust (command line only)",
            flag="--allow-pickle",
            command_line=True,
        ),
    )


def _keep_tiles():
    return field(
        default=False, metadata=doc("keep OUT/tiles/ after a finished run", flag="--keep-tiles")
    )


@dataclass
class MapConfig:
    """Everything ``gpom map`` does: what to read, how to model it, what to write."""

    log: str | None = field(
        default=None,
        metadata=doc(
            "the log file (or ROS 2 bag folder, folder of PCD scans, of scans with a poses "
            "file, or of depth-camera frames)",
            flag="LOG",
            path=True,
        ),
    )
    format: str = field(
        default="auto",
        metadata=doc(
            "log format (auto: guessed from the content)",
            choices=("auto", "g2o", "carmen", "rosbag", "pcd", "clouds", "depth"),
            flag="--format",
        ),
    )
    reader: dict[str, Any] = field(
        default_factory=dict,
        metadata=doc(
            "options of the log reader, e.g. reader.scan_topic: /scan (gpom.io)",
            flag="--set reader.KEY=V",
        ),
    )
    poses: str = field(
        default="given",
        metadata=doc(
            "given: the log's poses; odometry: dead reckoning with growing covariance; "
            "corrected: GTSAM loop closure (g2o)",
            choices=POSES,
            flag="--poses",
        ),
    )
    pose_covariance: str = field(
        default="relative",
        metadata=doc(
            "relative: each pose's covariance given the earliest pose within anchor_radius "
            "(what blurs a map); marginal: given the first pose (blurs large maps)",
            choices=POSE_COVARIANCES,
            flag="--pose-covariance",
        ),
    )
    anchor_radius: float = field(
        default=5.0,
        metadata=doc("[m] for relative pose covariances", check=_positive),
    )
    odometry_noise: OdometryNoise = field(default_factory=OdometryNoise, metadata=doc(""))
    stride: int = field(
        default=1, metadata=doc("use every stride-th scan", check=_at_least(1), flag="--stride")
    )
    max_scans: int | None = field(
        default=None,
        metadata=doc(
            "use at most this many scans (after stride)", check=_at_least(1), flag="--max-scans"
        ),
    )
    hold_out: int = field(
        default=0,
        metadata=doc(
            "hold out 1/N of the scans from the fit (hold_out_protocol) and score the map on "
            "them, raster and points, against an occupancy grid (2-D), OctoMap (gpom[octomap]) "
            "and BGKOctoMap (3-D) of the same scans: score.json, roc.png, reliability.png "
            "(0: off)",
            check=_hold_out,
            flag="--hold-out",
        ),
    )
    hold_out_protocol: str = field(
        default="blocks",
        metadata=doc(
            "blocks: every N-th block of 40 consecutive scans, free test points uniform along "
            "each beam up to 0.1 m short of the hit (the literature's); every: every N-th scan, "
            "free test points every 0.5 m from 0.25 m short of the hit; scans: every N-th scan, "
            "free test points as blocks' (sparse 3-D keyframes); rays: as scans, at most 2000 "
            "random rays of each held-out scan (dense LiDAR and depth); points: every N-th "
            "beam of every scan held out, the rest fitted, free test points as blocks' (one "
            "scan, or a few)",
            choices=HOLD_OUT_PROTOCOLS,
            flag="--hold-out-protocol",
        ),
    )
    sensor: SensorSettings = field(default_factory=SensorSettings, metadata=doc(""))
    resolution: float = field(
        default=0.1, metadata=doc("cell size of the map [m]", check=_positive, flag="--resolution")
    )
    region: Region | None = field(
        default=None,
        metadata=doc(
            "x0,y0,x1,y1 to map [m] (3-D: x0,y0,z0,x1,y1,z1; default: all the data)",
            check=_region,
            flag="--region",
        ),
    )
    thresholds: tuple[float, float] = field(
        default=(0.3, 0.7),
        metadata=doc(
            "free,occupied: P(occupied) <= free is free, >= occupied is occupied",
            check=_thresholds,
            flag="--thresholds",
        ),
    )
    model: ModelSettings = field(default_factory=ModelSettings, metadata=doc(""))
    out: str | None = field(
        default=None,
        metadata=doc("output folder (default ./gpom-map-<log name>)", flag="--out", path=True),
    )
    outputs: list[str] | None = field(
        default=None,
        metadata=doc(
            f"what to write, of {','.join(OUTPUTS)} (default: all whose library is installed, "
            "but rerun)",
            check=_outputs,
            flag="--outputs",
        ),
    )
    save_model: bool = field(
        default=False,
        metadata=doc(
            "also write the fitted model (model.gpom: data, safe to share)", flag="--save-model"
        ),
    )
    semantic: str = field(
        default="auto",
        metadata=doc(
            "the semantic map of the beams' class labels: semantic.npz, semantic.png (figures), "
            "semantic.ply (3-D, ply); auto: when the log's scans carry labels; on: the log must "
            "carry them",
            choices=SEMANTIC,
            flag="--semantic",
        ),
    )
    classes: str | None = field(
        default=None,
        metadata=doc(
            "class file naming and colouring the label ids (gpom's or SemanticKITTI's YAML; its "
            "learning_map and ignored id applied; default: 'class N', distinct colours)",
            flag="--classes",
            path=True,
        ),
    )
    prior: str | None = field(
        default=None,
        metadata=doc(
            "continue this saved model (gpom map --save-model) with the log's scans, which must "
            "be in the model's frame: its hyperparameters and PLSC are kept",
            flag="--prior",
            path=True,
        ),
    )
    allow_pickle: bool = _allow_pickle()
    workers: int | None = _workers("processes building the training points and computing tiles")
    executor: str = _executor()
    scheduler: str | None = _scheduler()
    keep_tiles: bool = _keep_tiles()


@dataclass
class QueryConfig:
    """``gpom query``: re-sample a saved model at another resolution or region, no refit."""

    model_file: str | None = field(
        default=None,
        metadata=doc("the model file (gpom map --save-model)", flag="MODEL", path=True),
    )
    resolution: float | None = field(
        default=None,
        metadata=doc("cell size [m] (default: the map's)", check=_positive, flag="--resolution"),
    )
    region: Region | None = field(
        default=None,
        metadata=doc("x0,y0,x1,y1 [m] (default: the map's)", check=_region, flag="--region"),
    )
    thresholds: tuple[float, float] | None = field(
        default=None,
        metadata=doc("free,occupied (default: the map's)", check=_thresholds, flag="--thresholds"),
    )
    out: str | None = field(
        default=None,
        metadata=doc("output folder (default ./gpom-query-<model name>)", flag="--out", path=True),
    )
    outputs: list[str] | None = field(
        default=None,
        metadata=doc(f"what to write, of {','.join(OUTPUTS)}", check=_outputs, flag="--outputs"),
    )
    workers: int | None = _workers("processes computing tiles")
    executor: str = _executor()
    scheduler: str | None = _scheduler()
    keep_tiles: bool = _keep_tiles()
    allow_pickle: bool = _allow_pickle()


ANIMATIONS = ("gif", "mp4", "none")
"""What ``gpom replay --animation`` writes: animation.gif, animation.mp4 (ffmpeg) or none."""


@dataclass
class ReplayConfig(MapConfig):
    """``gpom replay``: a log's scans fed to the map one at a time, in time order (every
    setting of ``gpom map``, and these)."""

    every: float = field(
        default=30.0,
        metadata=doc(
            "[s] of log time between whole-map snapshots (map_server + PNG; 3-D: PLY + PNG) "
            "(0: none)",
            check=_non_negative,
            flag="--every",
        ),
    )
    window: float = field(
        default=10.0,
        metadata=doc(
            "side of the square (3-D: cube) map around the robot kept current after each scan [m]",
            check=_positive,
            flag="--window",
        ),
    )
    fit_scans: int = field(
        default=200,
        metadata=doc(
            "the hyperparameters and the PLSC are fitted on the log's first this many scans, "
            "the rest are added by updates (ignored with --prior)",
            check=_at_least(1),
            flag="--fit-scans",
        ),
    )
    refit_share: float = field(
        default=0.5,
        metadata=doc(
            "while the log plays, a tile's GP is refitted once the observations added near it "
            "pass this share of those it was fitted on (0: after every change); the final map "
            "refits every changed tile",
            check=_non_negative,
            flag="--refit-share",
        ),
    )
    animation: str = field(
        default="gif",
        metadata=doc(
            "the map growing, one frame a snapshot: animation.gif, animation.mp4 (needs "
            "ffmpeg) or none (needs figures)",
            choices=ANIMATIONS,
            flag="--animation",
        ),
    )
