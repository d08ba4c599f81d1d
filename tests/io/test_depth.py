"""Depth-camera frames (7-Scenes, TUM RGB-D, ScanNet layouts), written here as tiny 16-bit PNGs
with a known camera and pose, read back as 3-D scans whose beams end where the pixels
back-project."""

import logging
import sys
from pathlib import Path

import numpy as np
import pytest

from gpom.core.geometry import beam_points, rotation_matrix
from gpom.core.scan import SensorModel
from gpom.errors import InputError
from gpom.io import guess_format, read_log
from gpom.io.depth import (
    INVALID_DEPTHS,
    MAX_RANGE,
    PIXEL_STRIDE,
    SEVEN_SCENES_INTRINSICS,
    TUM_INTRINSICS,
    camera_pose,
    depth_layout,
    kinect_depth_std,
    read_depth_folder,
)
from gpom.io.pcd import rpy_quaternion

Image = pytest.importorskip("PIL.Image")

SEVEN_SCENES = Path(__file__).resolve().parents[3] / "shared" / "data" / "3d" / "7scenes"

K = np.array([[5.0, 0.0, 3.5], [0.0, 6.0, 2.5], [0.0, 0.0, 1.0]])  # an 8 x 6 camera
H, W = 6, 8
rng = np.random.default_rng(11)
OPTICAL_TO_BODY = np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]])


def _transform(xyz, rpy):
    T = np.eye(4)
    T[:3, :3] = rotation_matrix(np.asarray(rpy, dtype=float))
    T[:3, 3] = xyz
    return T


def _depth(invalid=((0, 0), (5, 7)), low=500, high=3500):
    """Raw depth values [H, W] (millimetres here), 0 and 65535 at ``invalid``."""
    raw = rng.integers(low, high, (H, W)).astype(np.uint16)
    for k, (v, u) in enumerate(invalid):
        raw[v, u] = INVALID_DEPTHS[k % 2]
    return raw


def _png(path, raw):
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.asarray(raw, dtype=np.uint16)).save(path)


def _matrix_text(M):
    return "\n".join(" ".join(f"{v:.17g}" for v in row) for row in M) + "\n"


def _back_project(raw, T, scale, stride=1, intrinsics=K):
    """The world points of the valid pixels, computed here from the pinhole model."""
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    out = []
    for v in range(0, raw.shape[0], stride):
        for u in range(0, raw.shape[1], stride):
            d = int(raw[v, u])
            if d in INVALID_DEPTHS:
                continue
            z = d / scale
            p = np.array([(u - cx) * z / fx, (v - cy) * z / fy, z])
            out.append(T[:3, :3] @ p + T[:3, 3])
    return np.array(out)


def _ends(scan):
    return beam_points(scan.pose, scan.mount, scan.ranges, scan.bearings)


def _seven_scenes(folder, n=2, **kw):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "camera-intrinsics.txt").write_text(_matrix_text(K))
    frames = []
    for k in range(n):
        T = _transform(rng.uniform(-2, 2, 3), rng.uniform(-0.6, 0.6, 3))
        raw = _depth(**kw)
        _png(folder / f"frame-{5 * k:06d}.depth.png", raw)
        (folder / f"frame-{5 * k:06d}.pose.txt").write_text(_matrix_text(T))
        frames.append((raw, T))
    return frames


def test_7scenes_frames_end_where_their_pixels_back_project(tmp_path, caplog):
    frames = _seven_scenes(tmp_path, n=3)
    assert guess_format(tmp_path) == "depth" and depth_layout(tmp_path) == "7scenes"
    with caplog.at_level(logging.WARNING, logger="gpom.io.depth"):
        log = read_log(tmp_path, pixel_stride=1, up="+z")
    assert log.format == "depth" and len(log) == 3
    for scan, (raw, T) in zip(log.scans, frames, strict=True):
        assert scan.dim == 3 and scan.n_beams == H * W - 2
        np.testing.assert_allclose(_ends(scan), _back_project(raw, T, 1000.0), atol=1e-9)
        np.testing.assert_allclose(scan.pose[:3], T[:3, 3], atol=1e-12)
        # the pose is the camera's, its axes as a body's: x forward (optical z), y left, z up
        np.testing.assert_allclose(
            rotation_matrix(scan.pose[3:]), T[:3, :3] @ OPTICAL_TO_BODY.T, atol=1e-12
        )
        assert np.all(scan.bearings[:, 0] ** 2 + scan.bearings[:, 1] ** 2 < 1.5**2)
    assert log.skipped == {"invalid_readings": 6}
    warnings = [r.getMessage() for r in caplog.records]
    assert len(warnings) == 1 and "6 invalid depth readings" in warnings[0]
    assert "frame-000000.depth.png" in warnings[0]


def test_a_7scenes_scene_reads_its_sequences_in_order_with_the_kinects_intrinsics(tmp_path):
    """A scene as 7-Scenes ships it: seq-NN folders of frames, no intrinsics file; the
    sequences read in their order (seq-2 after seq-1, whatever the folders' listing), each
    pixel back-projected through 7-Scenes' stated Kinect intrinsics; a file says otherwise."""
    scene = tmp_path / "chess"
    second = _seven_scenes(scene / "seq-02", n=2)
    first = _seven_scenes(scene / "seq-01", n=1)
    (scene / "notes").mkdir()  # not a sequence
    for seq in ("seq-01", "seq-02"):
        (scene / seq / "camera-intrinsics.txt").unlink()
    assert guess_format(scene) == "depth" and depth_layout(scene) == "7scenes"
    log = read_log(scene, pixel_stride=1, up="+z")
    fx, fy, cx, cy = SEVEN_SCENES_INTRINSICS
    kinect = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    assert len(log) == 3
    for scan, (raw, T) in zip(log.scans, first + second, strict=True):
        want = _back_project(raw, T, 1000.0, intrinsics=kinect)
        np.testing.assert_allclose(_ends(scan), want, atol=1e-9)
    (scene / "camera-intrinsics.txt").write_text(_matrix_text(K))
    log = read_log(scene, pixel_stride=1, up="+z")
    np.testing.assert_allclose(_ends(log.scans[0]), _back_project(*first[0], 1000.0), atol=1e-9)


def test_camera_pose_round_trips_with_gpoms_rotation_matrix():
    for rpy in [*rng.uniform(-3, 3, (50, 3)), (0.3, np.pi / 2, -1.0), (0.2, -np.pi / 2, 2.0)]:
        T = _transform([1.0, -2.0, 0.5], rpy)
        pose = camera_pose(T)
        np.testing.assert_allclose(pose[:3], [1.0, -2.0, 0.5])
        np.testing.assert_allclose(rotation_matrix(pose[3:]), T[:3, :3], atol=1e-12)
    # a rotation given to a few digits (as files give them) is taken as the nearest rotation
    T = _transform([0, 0, 0], [0.1, 0.2, 0.3])
    T[:3, :3] = np.round(T[:3, :3], 6)
    np.testing.assert_allclose(rotation_matrix(camera_pose(T)[3:]), T[:3, :3], atol=2e-6)


def test_the_pixel_stride_keeps_every_nth_pixel_across_and_down(tmp_path):
    ((raw, T),) = _seven_scenes(tmp_path, n=1, invalid=((2, 2),))
    log = read_log(tmp_path, pixel_stride=2, up="+z")
    (scan,) = log.scans
    assert scan.n_beams == (H // 2) * (W // 2) - 1  # (2, 2) is kept, and invalid
    np.testing.assert_allclose(_ends(scan), _back_project(raw, T, 1000.0, stride=2), atol=1e-9)
    assert log.skipped == {"invalid_readings": 1}
    default = read_log(tmp_path, up="+z").scans[0]
    assert PIXEL_STRIDE == 4 and default.n_beams == 2 * 2  # rows 0, 4; columns 0, 4


def test_the_depth_scale_is_the_layouts_and_can_be_overridden(tmp_path):
    ((raw, T),) = _seven_scenes(tmp_path, n=1)
    mm = read_log(tmp_path, pixel_stride=1, up="+z").scans[0]
    half = read_log(tmp_path, pixel_stride=1, up="+z", depth_scale=2000).scans[0]
    np.testing.assert_allclose(half.ranges, mm.ranges / 2)
    np.testing.assert_allclose(half.bearings, mm.bearings)
    np.testing.assert_allclose(_ends(half), _back_project(raw, T, 2000.0), atol=1e-9)
    with pytest.raises(InputError, match="depth_scale"):
        read_log(tmp_path, depth_scale=0)


def test_far_readings_are_no_hits_and_the_noise_grows_with_depth(tmp_path):
    ((raw, _),) = _seven_scenes(tmp_path, n=1, invalid=(), low=1000, high=2000)
    raw[0, :] = 4500  # beyond a Kinect's 4 m: free space up to it, no hit
    _png(tmp_path / "frame-000000.depth.png", raw)
    log = read_log(tmp_path, pixel_stride=1, up="+z")
    (scan,) = log.scans
    far = scan.ranges >= MAX_RANGE
    assert far.sum() == W and not scan.hit_mask()[far].any() and scan.hit_mask()[~far].all()
    assert log.no_return.readings == W and log.no_return.free_to == MAX_RANGE
    # range noise: the median over the hits of the Kinect's depth std along each ray
    local = scan.ranges[~far] * np.cos(scan.bearings[~far, 1]) * np.cos(scan.bearings[~far, 0])
    want = np.median(kinect_depth_std(local) * scan.ranges[~far] / local)
    assert scan.sensor.range_std == pytest.approx(want, abs=5e-5)
    assert 0.0012 < scan.sensor.range_std < float(kinect_depth_std(2.0)) * 1.5
    assert scan.sensor.bearing_std == pytest.approx(0.8 / 5.5)  # 0.8 px over the mean focal
    fixed = read_log(tmp_path, sensor=SensorModel(range_std=0.05, max_range=10.0), up="+z")
    assert fixed.scans[0].sensor.range_std == 0.05 and fixed.scans[0].hit_mask().all()


def test_the_world_is_turned_so_that_the_cameras_up_is_z(tmp_path):
    # 7-Scenes' world is its first camera's optical frame: y down
    folder = tmp_path / "scene"
    folder.mkdir()
    (folder / "camera-intrinsics.txt").write_text(_matrix_text(K))
    raws, Ts = [], []
    for k in range(3):
        T = _transform([0.5 * k, 0.1, -0.3 * k], [0.05 * k, 0.3 * k, -0.1])  # about optical z
        raw = _depth()
        _png(folder / f"frame-{k:06d}.depth.png", raw)
        (folder / f"frame-{k:06d}.pose.txt").write_text(_matrix_text(T))
        raws.append(raw)
        Ts.append(T)
    log = read_log(folder, pixel_stride=1)  # up="auto": -y
    turn = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # -y -> +z, z -> +y
    for scan, raw, T in zip(log.scans, raws, Ts, strict=True):
        np.testing.assert_allclose(_ends(scan), _back_project(raw, T, 1000.0) @ turn.T, atol=1e-9)
    # the cameras are level: each body's z axis is the world's +z, give or take their roll
    ups = np.array([rotation_matrix(s.pose[3:])[:, 2] for s in log.scans])
    assert np.all(ups[:, 2] > 0.9)
    with pytest.raises(InputError, match=r"reader.up: one of"):
        read_log(folder, up="down")


def _tum(folder, intrinsics=None):
    """Frames at 0.0, 0.1, 0.2 and 0.5 s; ground truth at 0.005, 0.105, 0.19, 0.3 s."""
    (folder / "depth").mkdir(parents=True)
    lines = ["# depth maps", "# file: 'rgbd_dataset_test.bag'", "# timestamp filename"]
    raws = {}
    for t in (0.0, 0.1, 0.2, 0.5):
        name = f"depth/{1305031102 + t:.6f}.png"
        raw = _depth(low=2000, high=15000)  # 0.4 - 3 m at 5000 per metre
        _png(folder / name, raw)
        lines.append(f"{1305031102 + t:.6f} {name}")
        raws[t] = raw
    (folder / "depth.txt").write_text("\n".join(lines) + "\n")
    gt = ["# ground truth trajectory", "# timestamp tx ty tz qx qy qz qw"]
    poses = {}
    for t in (0.005, 0.105, 0.19, 0.3):
        T = _transform(rng.uniform(-1, 1, 3), rng.uniform(-0.5, 0.5, 3))
        w, x, y, z = rpy_quaternion(np.array(camera_pose(T)[3:]))
        gt.append(
            f"{1305031102 + t:.4f} {T[0, 3]:.17g} {T[1, 3]:.17g} {T[2, 3]:.17g} "
            f"{x:.17g} {y:.17g} {z:.17g} {w:.17g}"
        )
        poses[t] = T
    (folder / "groundtruth.txt").write_text("\n".join(gt) + "\n")
    if intrinsics is not None:
        (folder / "camera-intrinsics.txt").write_text(_matrix_text(intrinsics))
    return raws, poses


def test_tum_frames_take_the_nearest_ground_truth_within_20_ms(tmp_path, caplog):
    raws, poses = _tum(tmp_path)
    assert guess_format(tmp_path) == "depth" and depth_layout(tmp_path) == "tum"
    with caplog.at_level(logging.WARNING, logger="gpom.io.depth"):
        log = read_log(tmp_path, pixel_stride=1, up="+z")
    assert len(log) == 3  # 0.5 s has no pose within 0.02 s
    np.testing.assert_allclose(log.timestamps - 1305031102, [0.0, 0.1, 0.2], atol=1e-6)
    tum_K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])
    assert TUM_INTRINSICS == (525.0, 525.0, 319.5, 239.5)
    for scan, t, gt in zip(log.scans, (0.0, 0.1, 0.2), (0.005, 0.105, 0.19), strict=True):
        want = _back_project(raws[t], poses[gt], 5000.0, intrinsics=tum_K)
        np.testing.assert_allclose(_ends(scan), want, atol=1e-9)
    assert log.skipped == {"no_pose": 1, "invalid_readings": 6}
    messages = [r.getMessage() for r in caplog.records]
    assert any("1 depth frame without a ground-truth pose within 0.02 s" in m for m in messages)
    assert any("depth.txt:7" in m for m in messages)  # the dropped frame's line
    # a wider window takes the 0.3 s pose for the 0.5 s frame... not within 0.1 s
    assert len(read_log(tmp_path, max_time_difference=0.1)) == 3
    assert len(read_log(tmp_path, max_time_difference=0.25)) == 4


def test_tum_intrinsics_from_a_file_or_the_reader_option(tmp_path):
    raws, poses = _tum(tmp_path / "a", intrinsics=K)
    log = read_log(tmp_path / "a", pixel_stride=1, up="+z")
    np.testing.assert_allclose(_ends(log.scans[0]), _back_project(raws[0.0], poses[0.005], 5000.0))
    option = read_log(tmp_path / "a", pixel_stride=1, up="+z", intrinsics=[5.0, 6.0, 3.5, 2.5])
    np.testing.assert_allclose(_ends(option.scans[0]), _ends(log.scans[0]))


def test_scannet_exports_drop_frames_whose_pose_is_inf(tmp_path, caplog):
    (tmp_path / "intrinsic").mkdir()
    (tmp_path / "pose").mkdir()
    K4 = np.eye(4)
    K4[:3, :3] = K
    (tmp_path / "intrinsic" / "intrinsic_depth.txt").write_text(_matrix_text(K4))
    frames = {}
    for n in (0, 1, 2, 10):
        raw = _depth()
        T = _transform(rng.uniform(-3, 3, 3), rng.uniform(-0.5, 0.5, 3))
        _png(tmp_path / "depth" / f"{n}.png", raw)
        text = _matrix_text(T) if n != 2 else "-inf -inf -inf -inf\n" * 4
        (tmp_path / "pose" / f"{n}.txt").write_text(text)
        frames[n] = (raw, T)
    assert guess_format(tmp_path) == "depth" and depth_layout(tmp_path) == "scannet"
    with caplog.at_level(logging.WARNING, logger="gpom.io.depth"):
        log = read_log(tmp_path, pixel_stride=1, up="+z")
    assert len(log) == 3  # 0, 1, 10 in numeric order; 2 dropped
    for scan, n in zip(log.scans, (0, 1, 10), strict=True):
        raw, T = frames[n]
        np.testing.assert_allclose(_ends(scan), _back_project(raw, T, 1000.0), atol=1e-9)
    assert log.skipped == {"invalid_pose": 1, "invalid_readings": 6}
    messages = [r.getMessage() for r in caplog.records]
    assert any(
        "1 frame with inf or NaN in the pose dropped" in m and "2.png" in m for m in messages
    )


def test_bad_files_are_named_with_the_line_and_field(tmp_path):
    _seven_scenes(tmp_path, n=2)
    pose = tmp_path / "frame-000005.pose.txt"
    good = pose.read_text()
    pose.write_text(good.rsplit(" ", 1)[0] + "\n")  # 15 numbers
    with pytest.raises(
        InputError,
        match=r"frame-000005\.pose\.txt:4: pose field 'T\[3\]': "
        r"expected 4 numbers .* got 3",
    ):
        read_log(tmp_path)
    rows = [line.split() for line in good.splitlines()]
    rows[1][1] = "abc"
    pose.write_text("\n".join(" ".join(row) for row in rows) + "\n")
    with pytest.raises(
        InputError, match=r"pose\.txt:2: pose field 'T\[1\]\[1\]': expected a number"
    ):
        read_log(tmp_path)
    pose.write_text(_matrix_text(np.diag([2.0, 1, 1, 1])))
    with pytest.raises(
        InputError, match=r"pose\.txt: pose field 'T': the rotation is not orthonormal"
    ):
        read_log(tmp_path)
    pose.write_text(good)
    (tmp_path / "camera-intrinsics.txt").write_text("5 0 3.5\n0 6 2.5\n")
    with pytest.raises(InputError, match=r"camera-intrinsics\.txt: intrinsics field 'K'"):
        read_log(tmp_path)
    (tmp_path / "camera-intrinsics.txt").unlink()
    with pytest.raises(InputError, match=r"camera-intrinsics\.txt: no such intrinsics file"):
        read_log(tmp_path)
    (tmp_path / "camera-intrinsics.txt").write_text(_matrix_text(K))
    with pytest.raises(InputError, match=r"reader.intrinsics: a file, a 3 x 3 matrix"):
        read_depth_folder(tmp_path, intrinsics=["a", 1, 2, 3])
    with pytest.raises(InputError, match=r"reader.intrinsics: intrinsics field 'K': the focal"):
        read_depth_folder(tmp_path, intrinsics=[0, 5, 3, 2])
    Image.fromarray(np.full((H, W), 7, np.uint8)).save(tmp_path / "frame-000005.depth.png")
    with pytest.raises(
        InputError,
        match=r"frame-000005\.depth\.png: field 'mode': a depth image "
        r"is 16-bit single channel, this one is L",
    ):
        read_log(tmp_path)
    Image.fromarray(np.zeros((H, W, 3), np.uint8)).save(tmp_path / "frame-000005.depth.png")
    with pytest.raises(InputError, match=r"this one is RGB"):
        read_log(tmp_path)
    (tmp_path / "frame-000005.depth.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match=r"frame-000005\.depth\.png: not a readable image"):
        read_log(tmp_path)
    (tmp_path / "frame-000005.pose.txt").unlink()
    with pytest.raises(InputError, match=r"frame-000005\.pose\.txt: no such pose file"):
        read_log(tmp_path)
    with pytest.raises(InputError, match=r"reader.pixel_stride"):
        read_depth_folder(tmp_path, pixel_stride=0)
    with pytest.raises(InputError, match=r"reader.layout: one of"):
        read_depth_folder(tmp_path, layout="kinect")


def test_bad_tum_files_are_named_with_the_line_and_field(tmp_path):
    _tum(tmp_path)
    gt = tmp_path / "groundtruth.txt"
    lines = gt.read_text().splitlines()
    gt.write_text("\n".join([*lines[:3], " ".join(lines[3].split()[:7])]) + "\n")
    with pytest.raises(InputError, match=r"groundtruth\.txt:4: groundtruth expected 8 fields"):
        read_log(tmp_path)
    fields = lines[3].split()
    gt.write_text("\n".join([*lines[:3], " ".join([*fields[:5], "x", *fields[6:]])]) + "\n")
    with pytest.raises(InputError, match=r"groundtruth\.txt:4: groundtruth field 'qy': expected"):
        read_log(tmp_path)
    gt.write_text("\n".join([*lines[:3], " ".join([*fields[:4], "0", "0", "0", "0"])]) + "\n")
    with pytest.raises(InputError, match=r"groundtruth\.txt:4: .*the quaternion is zero"):
        read_log(tmp_path)
    gt.unlink()
    with pytest.raises(InputError, match=r"groundtruth\.txt: no such file"):
        read_log(tmp_path)
    _tum(tmp_path / "b")
    depth_txt = tmp_path / "b" / "depth.txt"
    depth_txt.write_text(depth_txt.read_text() + "1305031103.0 depth/missing.png\n")
    with pytest.raises(InputError, match=r"depth\.txt:8: depth field 'filename': no such file"):
        read_log(tmp_path / "b")
    depth_txt.write_text("abc depth/x.png\n")
    with pytest.raises(InputError, match=r"depth\.txt:1: depth field 'timestamp': expected a "):
        read_log(tmp_path / "b")


def test_without_pillow_the_error_says_what_to_install(tmp_path, monkeypatch):
    _seven_scenes(tmp_path, n=1)
    assert guess_format(tmp_path) == "depth"  # guessing needs no Pillow
    monkeypatch.setitem(sys.modules, "PIL", None)
    with pytest.raises(InputError, match=r"needs Pillow: pip install 'gpom\[depth\]'"):
        read_log(tmp_path)


def test_a_folder_without_depth_frames_is_not_guessed_as_one(tmp_path):
    (tmp_path / "notes.txt").write_text("hello\n")
    assert depth_layout(tmp_path) is None
    with pytest.raises(InputError, match="depth frames"):
        guess_format(tmp_path)
    with pytest.raises(InputError, match="no depth frames"):
        read_depth_folder(tmp_path)


@pytest.mark.skipif(not SEVEN_SCENES.is_dir(), reason="the 7-Scenes frames are not here")
def test_real_7scenes_frames_land_in_a_room():
    log = read_log(SEVEN_SCENES, pixel_stride=16)  # 40 x 30 rays a frame
    assert log.format == "depth" and len(log) == 200
    few = log.subset(slice(0, 200, 40))  # what gpom map --stride 40 keeps
    hits = np.concatenate(
        [beam_points(s.pose, s.mount, s.ranges, s.bearings)[s.hit_mask()] for s in few.scans]
    )
    assert len(hits) > 5 * 40 * 30 * 0.7
    lo, hi = np.percentile(hits, 1, axis=0), np.percentile(hits, 99, axis=0)
    assert np.all(hi - lo < 6.0) and np.all(hi - lo > 0.5)  # a room, metres across
    cams = log.poses[:, :3]
    assert np.all(cams.min(axis=0) > lo - 2.0) and np.all(cams.max(axis=0) < hi + 2.0)
    # z up: the cameras are held level (the world turned from 7-Scenes' y down)
    ups = np.array([rotation_matrix(s.pose[3:])[:, 2] for s in log.scans])
    assert np.mean(ups[:, 2]) > 0.9
    assert 1.0 < hi[2] - lo[2] < 3.5  # floor to ceiling, or what the camera saw of it
    stds = np.array([s.sensor.range_std for s in log.scans])
    assert np.all((stds > 0.0012) & (stds < 0.03))
    assert 0.05 < log.skipped["invalid_readings"] / (200 * 40 * 30) < 0.3


def test_select_reads_only_the_frames_taken(tmp_path, monkeypatch):
    import gpom.io.depth as depth

    _seven_scenes(tmp_path, n=5)
    whole = read_depth_folder(tmp_path)
    decoded = []
    real = depth.read_depth_png
    monkeypatch.setattr(depth, "read_depth_png", lambda p: decoded.append(p) or real(p))
    some = read_depth_folder(tmp_path, select=slice(1, None, 2))
    assert len(decoded) == 2 == len(some)
    for a, b in zip(some.scans, whole.scans[1::2], strict=True):
        np.testing.assert_array_equal(a.ranges, b.ranges)
        np.testing.assert_array_equal(a.pose, b.pose)
