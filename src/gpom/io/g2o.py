"""g2o pose graphs with laser scans (``VERTEX_SE2``, ``EDGE_SE2``, ``ROBOTLASER1``).

Layout::

    VERTEX_SE2 id x y theta
    ROBOTLASER1 ...              a CARMEN laser message (see gpom.io.carmen), data of the vertex
                                 on the line before it, as g2o itself attaches data
    EDGE_SE2 i j dx dy dtheta I11 I12 I13 I22 I23 I33     information matrix, upper triangle
    #SEQUENTIAL ...              comment lines that mark blocks: edges after ``#LOOP`` are loop
    #LOOP ...                    closures; so is any edge with j != i + 1

The MIT Killian Court file of ``rtb-data`` is written this way: ``VERTEX_SE2`` and
``ROBOTLASER1`` alternate (one scan per vertex; its laser and robot poses equal the vertex's to
6 decimals, so the mounting offset is zero), then ``#SEQUENTIAL EDGES`` with the odometry edges
``i -> i+1`` (not in order), then ``#LOOP EDGES``. A scan's pose in the :class:`~gpom.io.Log` is
its vertex's pose. Other g2o types (``FIX``, ``VERTEX_XY``, ``EDGE_SE2_XY``...) are skipped and
counted. Plain, gzip and zip files (a zip holding one ``.g2o``) are read as streams.

Bad values: invalid readings (NaN, negative, zero) are NaN in their scans and counted, as in
:mod:`gpom.io.carmen`, with one warning per log. A ``ROBOTLASER1`` whose laser or robot pose is
beyond :data:`gpom.io._text.MAX_POSE_XY` is dropped (``skipped["absurd_pose"]``, one warning);
a ``VERTEX_SE2`` pose or ``EDGE_SE2`` measurement beyond it, or any non-finite one, is an
:class:`InputError`: the graph needs them.
"""

from __future__ import annotations

import logging
from collections import Counter
from pathlib import Path

import numpy as np

from gpom.core.scan import Scan
from gpom.errors import InputError
from gpom.io._text import AbsurdPose, Line, Tally, open_text, text_lines
from gpom.io.carmen import (
    SensorCache,
    format_floats,
    format_robotlaser,
    parse_robotlaser,
    warn_bad_values,
)
from gpom.io.log import NO_RETURN_RANGE, Edge, Log, PoseGraph, mark_no_return, most_common_sensor

__all__ = ["read_g2o", "write_g2o"]

logger = logging.getLogger(__name__)

_TRIU = np.triu_indices(3)


def information_from_upper(values: np.ndarray) -> np.ndarray:
    """The symmetric ``[..., 3, 3]`` matrix from its upper triangle ``[..., 6]`` (row-major)."""
    values = np.asarray(values, dtype=float)
    out = np.zeros((*values.shape[:-1], 3, 3))
    out[..., _TRIU[0], _TRIU[1]] = values
    out[..., _TRIU[1], _TRIU[0]] = values
    return out


def read_g2o(path: str | Path, *, no_return_range: float | None = NO_RETURN_RANGE) -> Log:
    """Read a 2D g2o file with its laser scans (plain, gzip, or a zip holding one ``.g2o``).

    Parameters
    ----------
    path : the file.
    no_return_range : how far a no-return reading is free space [m] (its sensor's
        ``no_return_range``; :data:`gpom.io.log.NO_RETURN_RANGE` by default, None: up to the
        maximum range). The no-return marker is found in the readings
        (:func:`gpom.io.log.detect_no_return`) and reported in ``Log.no_return``.

    Returns
    -------
    Log : ``scans`` (each at its vertex's pose, zero covariance), ``graph`` (vertices as the file
        gives them, sequential and loop edges), ``scan_vertex`` (each scan's vertex index),
        ``sensor`` from the ``ROBOTLASER1`` fields; ``odometry`` is None (see
        :func:`gpom.poses.graph_dead_reckoning` for the odometry the sequential edges give).
    """
    sensors = SensorCache()
    vertex_ids: list[int] = []
    vertices: list[np.ndarray] = []
    index_of: dict[int, int] = {}
    scans: list[Scan] = []
    scan_vertex: list[int] = []
    raw_edges: list[tuple[int, int, int, np.ndarray, np.ndarray, bool]] = []
    skipped: Counter[str] = Counter()
    invalid, absurd = Tally(), Tally()
    in_loop_block = False
    with open_text(path, suffixes=(".g2o",)) as (name, stream):
        for lineno, text in text_lines(name, stream):
            tokens = text.split()
            if not tokens:
                continue
            if tokens[0].startswith("#"):
                marker = text.lstrip("# \t").upper()
                if marker.startswith("LOOP"):
                    in_loop_block = True
                elif marker.startswith("SEQUENTIAL"):
                    in_loop_block = False
                continue
            line = Line(name, lineno, tokens)
            if line.tag == "VERTEX_SE2":
                line.need(5, "id x y theta")
                vid = line.int(1, "id")
                if vid in index_of:
                    raise line.error(f"field 'id': vertex {vid} defined twice")
                index_of[vid] = len(vertices)
                vertex_ids.append(vid)
                vertices.append(line.pose(2, "pose"))
            elif line.tag == "EDGE_SE2":
                line.need(12, "i j dx dy dtheta and 6 information entries")
                i = line.int(1, "i")
                j = line.int(2, "j")
                z = line.pose(3, "measurement")
                info = line.floats(6, 6, "information")
                raw_edges.append((lineno, i, j, z, info, in_loop_block or j != i + 1))
            elif line.tag == "ROBOTLASER1":
                if not vertices:
                    raise line.error("comes before any VERTEX_SE2: no vertex to attach it to")
                try:
                    scans.append(parse_robotlaser(line, sensors, vertices[-1], invalid))
                except AbsurdPose as exc:
                    absurd.add(exc.where)
                    skipped["absurd_pose"] += 1
                    continue
                scan_vertex.append(len(vertices) - 1)
            else:
                skipped[line.tag] += 1
    if not vertices:
        raise InputError(f"{name}: no VERTEX_SE2 found (empty file or not a 2D g2o file)")

    sequential: list[Edge] = []
    loops: list[Edge] = []
    infos = information_from_upper(np.array([e[4] for e in raw_edges]).reshape(-1, 6))
    eig_min = np.linalg.eigvalsh(infos).min(axis=1) if raw_edges else np.zeros(0)
    for (lineno, i, j, z, _, is_loop), info, lam in zip(raw_edges, infos, eig_min, strict=True):
        for field, vid in (("i", i), ("j", j)):
            if vid not in index_of:
                raise InputError(
                    f"{name}:{lineno}: EDGE_SE2 field '{field}': no VERTEX_SE2 with id {vid}"
                )
        if not lam > 0:
            raise InputError(
                f"{name}:{lineno}: EDGE_SE2 field 'information': not positive definite "
                f"(smallest eigenvalue {lam:.3g})"
            )
        edge = Edge(index_of[i], index_of[j], z, info)
        (loops if is_loop else sequential).append(edge)
    sequential.sort(key=lambda e: e.i)
    graph = PoseGraph(
        vertices=np.array(vertices),
        vertex_ids=np.array(vertex_ids, dtype=int),
        sequential=sequential,
        loops=loops,
    )
    if skipped:
        logger.info("%s: skipped lines %s", name, dict(skipped))
    warn_bad_values(logger, name, invalid, absurd, skipped)
    logger.info(
        "%s: %d vertices, %d sequential and %d loop edges, %d scans",
        name,
        graph.n_vertices,
        len(sequential),
        len(loops),
        len(scans),
    )
    scans, no_return = mark_no_return(scans, no_return_range)
    return Log(
        scans=scans,
        source=str(path),
        format="g2o",
        no_return=no_return,
        sensor=most_common_sensor(scans),
        graph=graph,
        scan_vertex=np.array(scan_vertex, dtype=int),
        skipped=dict(skipped),
    )


def write_g2o(log: Log, path: str | Path) -> None:
    """Write a :class:`~gpom.io.Log` with a pose graph as g2o, in the layout :func:`read_g2o` reads.

    Each vertex is followed by the ``ROBOTLASER1`` lines of its scans (at the scans' poses);
    then ``#SEQUENTIAL EDGES`` and ``#LOOP EDGES``. Pose covariances are not part of the format.
    """
    graph = log.graph
    if graph is None or log.scan_vertex is None:
        raise InputError("write_g2o: the log has no pose graph")
    by_vertex: dict[int, list[Scan]] = {}
    for scan, k in zip(log.scans, log.scan_vertex, strict=True):
        by_vertex.setdefault(int(k), []).append(scan)
    ids = graph.vertex_ids

    def edge_line(e: Edge) -> str:
        values = format_floats([*e.measurement, *e.information[_TRIU]])
        return f"EDGE_SE2 {ids[e.i]} {ids[e.j]} {values}"

    with Path(path).open("w", encoding="utf-8") as fh:
        for k, (vid, pose) in enumerate(zip(ids, graph.vertices, strict=True)):
            fh.write(f"VERTEX_SE2 {vid} {format_floats(pose)}\n")
            for scan in by_vertex.get(k, []):
                fh.write(format_robotlaser(scan) + "\n")
        fh.write("#SEQUENTIAL EDGES\n")
        for e in graph.sequential:
            fh.write(edge_line(e) + "\n")
        fh.write("#LOOP EDGES\n")
        for e in graph.loops:
            fh.write(edge_line(e) + "\n")
