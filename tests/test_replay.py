"""Replaying a log: the window around the robot, tile refits with a tolerance, ``gpom replay``."""

import json
import logging
from dataclasses import replace

import numpy as np
import pytest

from gpom import GPOccupancyMap
from gpom.cli import main
from gpom.core.window import LocalWindow
from gpom.io import Log
from gpom.io.model import load_model
from gpom.io.outputs import load_npz
from gpom.replay import latency, log_times, replay_scans
from scenes import cube_room_scans, room_scans
from tiny_logs import FAST_YAML, write_room_carmen

FAST = dict(optimize=False, quadrature_points=2, max_points=80, n_restarts=0, free_spacing=0.6)


@pytest.fixture(scope="module")
def scans():
    return room_scans(n_poses=10, n_beams=60, seed=2, pose_std=(0.02, 0.02, 0.01))


def _window_equals_grid(model, window, centre):
    got = window.around(centre)
    want = model.grid(window.bounds(centre), window.resolution)
    assert got.shape == want.shape == (window.n, window.n)
    np.testing.assert_allclose(got.origin, want.origin, atol=1e-12)
    np.testing.assert_allclose(got.mean, want.mean, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.variance, want.variance, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.probability, want.probability, rtol=0, atol=1e-9)
    return got


def test_the_window_is_the_grid_of_its_bounds_and_reuses_unchanged_tiles(scans):
    model = GPOccupancyMap(**FAST).fit(scans[:4])
    window = LocalWindow(model, 7.0, 0.25)
    _window_equals_grid(model, window, np.array([0.3, -0.2]))
    assert window.predicted > 0
    before = window.predicted
    window.around(np.array([0.3, -0.2]))
    assert window.predicted == before  # nothing changed: every tile's cells reused
    window.around(np.array([0.35, -0.1]))  # moved within the same tiles
    assert window.predicted == before
    model.update(scans[4:6])  # tolerance 0: the tiles the scans touched are predicted again
    got = _window_equals_grid(model, window, np.array([0.35, -0.1]))
    assert window.predicted > before
    assert np.ptp(got.probability) > 0.5  # a map, not the prior


def test_a_region_reuses_tiles_whose_gp_the_map_let_go_until_their_data_change(scans):
    model = GPOccupancyMap(**FAST).fit(scans[:4])
    window = LocalWindow(model, 7.0, 0.25)
    centre = np.array([0.3, -0.2])
    first = window.around(centre)
    before = window.predicted
    model.state_.forget()  # every GP let go: not a change of data...
    model.state_._epoch -= 1  # ...as the cache's eviction lets them go (hyperparameters kept)
    again = window.around(centre)
    assert window.predicted == before  # the blocks stand: a refit would predict the same
    np.testing.assert_array_equal(again.probability, first.probability)
    model.state_.forget()  # the hyperparameters changed: every block predicted again
    window.around(centre)
    assert window.predicted > before
    before = window.predicted
    model.state_.forget()
    model.state_._epoch -= 1
    few = room_scans(n_poses=1, n_beams=2, seed=5)  # two beams: new data in a few tiles
    model.update(few)  # those are predicted again, only those
    _window_equals_grid(model, window, centre)
    again = window.predicted - before
    assert 0 < again < len(window._blocks)


def test_the_refit_share_counts_what_was_added_after_the_cache_let_the_gp_go(scans):
    model = GPOccupancyMap(**FAST).fit(scans[:4])
    state = model.state_
    state.cache, state.tolerance = 2, 1e9  # GPs let go at once; nothing added is enough
    window = LocalWindow(model, 7.0, 0.25)
    centre = np.array([0.3, -0.2])
    window.around(centre)
    assert len(state._gps) <= 2 < len(window._blocks)
    before = window.predicted
    model.update(scans[4:6])  # within the tolerance: every block stands, kept GP or not
    window.around(centre)
    assert window.predicted == before
    state.tolerance = 1e-9  # now any addition is too much: the tiles it reaches again
    model.update(room_scans(n_poses=1, n_beams=2, seed=5))
    window.around(centre)
    assert 0 < window.predicted - before < len(window._blocks)


def test_prepare_readies_a_region_a_few_tiles_at_a_time(scans):
    model = GPOccupancyMap(**FAST).fit(scans[:6])
    window = LocalWindow(model, 7.0, 0.25)
    bounds = window.bounds(np.array([0.3, -0.2]))
    left = [window.prepare(bounds, 3)]
    while left[-1] > 0:
        before = sum(model.state_.cached(np.array(k)) is not None for k in window._blocks)
        left.append(window.prepare(bounds, 3))
        after = sum(model.state_.cached(np.array(k)) is not None for k in window._blocks)
        assert after - before <= 3  # at most 3 tiles with data a call
        assert len(left) < 50
    assert len(left) > 2 and left == sorted(left, reverse=True)
    before = window.predicted
    got = _window_equals_grid(model, window, np.array([0.3, -0.2]))
    new = window.predicted - before
    # the region predicts again only the tiles without data (the prior, no GP to keep)
    assert new == got.info["tiles"] - sum(
        model.state_.cached(np.array(k)) is not None for k in window._blocks
    )


def test_a_refit_share_keeps_tile_gps_until_enough_is_added(scans):
    model = GPOccupancyMap(**FAST).fit(scans[:6])
    model.state_.tolerance = 1e9  # never refit: the cached GPs stay
    X = np.random.default_rng(0).uniform(-2.5, 2.5, size=(300, 2))
    p0 = model.predict_proba(X)
    cached = list(model.state_._gps)
    model.update(scans[6:])
    assert list(model.state_._gps) == cached
    np.testing.assert_array_equal(model.predict_proba(X), p0)  # stale on purpose
    model.state_.tolerance = 0.01  # a small share: the next sighting drops them
    model.update(scans[:1])
    assert len(model.state_._gps) < len(cached)
    model.state_.tolerance = 0.0
    model.state_.forget()
    batch = GPOccupancyMap(**FAST).fit(scans[:6]).update(scans[6:]).update(scans[:1])
    np.testing.assert_allclose(model.predict_proba(X), batch.predict_proba(X), atol=1e-12)


def test_replay_scans_measures_each_scan_and_the_growth(scans):
    model = GPOccupancyMap(**FAST).fit(scans[:3])
    seen = []
    times = np.arange(3.0, 10.0)
    out = replay_scans(
        model,
        scans[3:],
        times,
        window=3.0,
        resolution=0.25,
        every=2.0,
        snapshot=lambda t, n: seen.append((t, n)),
        last_snapshot=2.0,
    )
    assert model.n_scans_ == 10 and model.updates_["updated_scans"] == 7
    assert len(out["update"]) == len(out["window"]) == 7 and (out["window"] > 0).all()
    assert seen == [(4.0, 5), (6.0, 7), (8.0, 9)]
    growth = np.array(out["growth"])
    assert growth[0, 0] == 3 and growth[-1, 0] == 10
    assert np.all(np.diff(growth[:, 1]) >= 0)  # points never shrink
    # the same room over and over: the observations grow faster than the points
    assert growth[-1, 2] / growth[0, 2] > growth[-1, 1] / growth[0, 1]
    assert latency(out["update"])["n"] == 7 and latency(np.zeros(0)) == {"n": 0}


def test_log_times_sort_by_timestamp_or_fall_back_to_the_scan_index(scans, caplog):
    stamped = [
        replace(s, timestamp=t) for s, t in zip(scans[:4], (5.0, 6.0, 5.5, 9.0), strict=True)
    ]
    with caplog.at_level(logging.WARNING, logger="gpom.replay"):
        t, order, source = log_times(Log(stamped, source="x.log", format="carmen"))
    assert source == "timestamps" and list(order) == [0, 2, 1, 3]
    np.testing.assert_array_equal(t, [0.0, 0.5, 1.0, 4.0])
    assert "not in time order" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="gpom.replay"):
        t, order, source = log_times(Log(list(scans[:4]), source="y.log", format="g2o"))
    assert source == "scan index" and list(t) == [0, 1, 2, 3]
    assert "y.log: 4 of 4 scans carry no timestamp" in caplog.text
    caplog.clear()
    for times in ((0.0, 0.0, 0.0, 0.0), (1.13486e9, 1.13486e9, 1.13486e9, 1.13487e9)):
        coarse = [replace(s, timestamp=v) for s, v in zip(scans[:4], times, strict=True)]
        with caplog.at_level(logging.WARNING, logger="gpom.replay"):
            t, order, source = log_times(Log(coarse, source="z.log", format="carmen"))
        assert source == "scan index" and list(t) == [0, 1, 2, 3] and list(order) == [0, 1, 2, 3]
        assert "z.log: " in caplog.text and "carry the timestamp of the scan before" in caplog.text
    ties = [replace(s, timestamp=v) for s, v in zip(scans[:4], (1.0, 1.0, 2.0, 3.0), strict=True)]
    assert log_times(Log(ties, source="w.log", format="carmen"))[2] == "timestamps"


@pytest.fixture
def work(tmp_path, monkeypatch):
    (tmp_path / "fast.yaml").write_text(FAST_YAML)
    write_room_carmen(tmp_path / "room.log", n_poses=9, n_beams=40)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_gpom_replay_on_a_tiny_log(work, capsys):
    flags = ["--config", "fast.yaml", "--fit-scans", "3", "--every", "2", "--window", "4"]
    assert main(["replay", "room.log", "--out", "r", "--save-model", *flags]) == 0
    printed = capsys.readouterr().out
    assert "update of one scan" in printed and "real-time factor" in printed
    summary = json.loads((work / "r" / "summary.json").read_text())
    r = summary["replay"]
    assert r["scans"] == 9 and r["fit_scans"] == 3 and r["time"] == "timestamps"
    assert r["update"]["n"] == r["window"]["n"] == 6
    assert r["log_seconds"] == 8.0 and r["realtime_factor"] > 0
    assert r["snapshots"]["count"] == 4  # after the fit (2 s), then at 4, 6 and 8 s
    snaps = sorted(p.name for p in (work / "r" / "snapshots").iterdir())
    assert snaps[:3] == ["map_000002s.pgm", "map_000002s.png", "map_000002s.yaml"]
    assert len(snaps) == 12
    detail = json.loads((work / "r" / "replay.json").read_text())
    assert len(detail["update_ms"]) == 6 and detail["growth"][-1][0] == 9
    for name in ("animation.gif", "growth.png"):
        assert (work / "r" / name).stat().st_size > 0
    # the final outputs are gpom map's
    assert main(["-q", "map", "room.log", "--out", "m", "--config", "fast.yaml"]) == 0
    mapped = {p.name for p in (work / "m").iterdir()}
    replayed = {p.name for p in (work / "r").iterdir()}
    assert mapped <= replayed
    assert replayed - mapped == {
        "replay.json",
        "growth.png",
        "animation.gif",
        "snapshots",
        "model.gpom",
    }
    # and the final map is the fit on the first scans updated with the rest, every tile refitted
    saved = load_model(work / "r" / "model.gpom").model
    assert saved.updates_["fitted_scans"] == 3 and saved.updates_["updated_scans"] == 6
    grid = load_npz(work / "r" / "map.npz")
    x0, y0, x1, y1 = grid.extent
    saved.state_.forget()
    again = saved.grid((x0, y0, x1, y1), grid.resolution)
    np.testing.assert_allclose(grid.probability, again.probability, atol=1e-9)


def test_gpom_replay_refuses_what_it_cannot_do(work, capsys):
    base = ["replay", "room.log", "--config", "fast.yaml", "--out", "r"]
    assert main([*base, "--set", "hold_out=5"]) == 2
    assert "hold_out: not with gpom replay" in capsys.readouterr().err
    assert main([*base, "--fit-scans", "0"]) == 2
    assert "fit_scans" in capsys.readouterr().err
    assert main([*base, "--outputs", "npz", "--animation", "gif"]) == 2
    assert "needs the figures output" in capsys.readouterr().err


def test_updates_warn_once_a_model_about_a_wide_heading_spread(caplog):
    wide = room_scans(n_poses=6, n_beams=30, seed=4, pose_std=(0.02, 0.02, 0.3))
    model = GPOccupancyMap(**FAST).fit(wide[:2])
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        for s in wide[2:]:
            model.update([s])
    assert caplog.text.count("angular standard deviation above") == 1


def test_gpom_replay_continues_a_saved_model(work):
    fast = ["--config", "fast.yaml"]
    assert main(["-q", "map", "room.log", "--out", "m", "--save-model", *fast]) == 0
    flags = ["--prior", "m/model.gpom", "--every", "0", "--save-model", *fast]
    assert main(["-q", "replay", "room.log", "--out", "r", *flags]) == 0
    r = json.loads((work / "r" / "summary.json").read_text())
    assert r["replay"]["fit_scans"] == 0 and r["replay"]["update"]["n"] == 9
    assert r["replay"]["snapshots"]["count"] == 0 and not any((work / "r" / "snapshots").iterdir())
    saved = load_model(work / "r" / "model.gpom").model
    assert saved.updates_["fitted_scans"] == 9 and saved.updates_["updated_scans"] == 9


def test_gpom_replay_records_the_growth_for_rerun(work):
    chunk = pytest.importorskip("rerun.chunk")
    flags = ["--config", "fast.yaml", "--fit-scans", "3", "--every", "2", "--window", "4"]
    args = ["-q", "replay", "room.log", "--out", "r", "--outputs", "npz,rerun", *flags]
    assert main([*args, "--animation", "none"]) == 0
    rows: dict[str, int] = {}
    for ch in chunk.RrdReader(work / "r" / "map.rrd").stream():
        rows[str(ch.entity_path)] = rows.get(str(ch.entity_path), 0) + ch.num_rows
    # the four snapshots and the final map, each an image and the robot's place
    assert rows["/map/growth"] == 5 and rows["/world/robot"] == 5
    assert rows["/world/map/occupied"] == 1 and rows["/world/scans"] >= 2


def test_the_3d_window_is_the_grid_of_its_cube_and_reuses_unchanged_tiles():
    cube = cube_room_scans(n_poses=5, n_azimuth=24, n_elevation=8, seed=3)
    model = GPOccupancyMap(**FAST).fit(cube[:3])
    window = LocalWindow(model, 2.0, 0.25)
    centre = np.array([0.2, -0.1, 1.1])
    got = window.around(centre)
    want = model.grid(window.bounds(centre), window.resolution)
    assert got.shape == want.shape == (window.n, window.n, window.n)
    np.testing.assert_allclose(got.origin, want.origin, atol=1e-12)
    for name in ("mean", "variance", "probability"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=0, atol=1e-9)
    before = window.predicted
    window.around(centre + 0.05)  # the same tiles: every one's voxels reused
    assert window.predicted == before
    model.update(cube[3:])
    moved = centre + np.array([0.3, 0.0, 0.0])
    again = window.around(moved)
    np.testing.assert_allclose(
        again.probability,
        model.grid(window.bounds(moved), window.resolution).probability,
        rtol=0,
        atol=1e-9,
    )
    assert window.predicted > before
    # the room's free space, not the prior: nearly every voxel far from the prior's probability
    from gpom.core.calibration import prior_variance

    p_prior = model.proba_from_latent(np.zeros(1), np.array([prior_variance(model)]))[0]
    assert np.mean(np.abs(again.probability - p_prior) > 0.1) > 0.9
    assert np.mean(again.classes == 0) > 0.5


def test_gpom_replay_grows_a_3d_map_from_pcd_scans(tmp_path, capsys):
    pypcd4 = pytest.importorskip("pypcd4")
    from gpom.core.geometry import beam_points
    from gpom.io.pcd import rpy_quaternion
    from gpom.io.ply import read_ply

    folder = tmp_path / "room"
    folder.mkdir()
    for k, s in enumerate(cube_room_scans(n_poses=5, range_std=0.0, seed=4), start=1):
        world = beam_points(s.pose, s.mount, s.ranges, s.bearings).astype(np.float32)
        cloud = pypcd4.PointCloud.from_xyz_points(world)
        cloud.metadata.viewpoint = (*s.pose[:3], *rpy_quaternion(s.pose[3:]))
        cloud.save(folder / f"room_{k}.pcd")
    (tmp_path / "fast.yaml").write_text(FAST_YAML)
    out = tmp_path / "r"
    flags = ["--config", str(tmp_path / "fast.yaml"), "--fit-scans", "3", "--every", "1"]
    args = ["replay", str(folder), "--out", str(out), "--window", "2", "--save-model", *flags]
    assert main([*args, "--resolution", "0.25", "--outputs", "npz,ply,figures"]) == 0
    assert "real-time factor" in capsys.readouterr().out
    r = json.loads((out / "summary.json").read_text())["replay"]
    assert r["scans"] == 5 and r["fit_scans"] == 3 and r["time"] == "scan index"
    assert r["update"]["n"] == r["window"]["n"] == 2
    assert r["snapshots"]["count"] == 3  # after the fit, then after each scan
    snaps = sorted(p.name for p in (out / "snapshots").iterdir())
    assert snaps == [f"map_00000{t}s.{e}" for t in (2, 3, 4) for e in ("ply", "png")]
    grid = load_npz(out / "map.npz")
    assert grid.dim == 3
    # the last snapshot: the map before the tiles below refit_share were refitted
    last = read_ply(out / "snapshots" / "map_000004s.ply")
    occupied = int((grid.classes == 1).sum())
    assert 0 < occupied < grid.classes.size and abs(len(last) - occupied) <= 0.02 * occupied
    assert np.all(last["probability"] >= grid.thresholds[1])
    for name in ("animation.gif", "growth.png", "slices.png", "occupied.ply"):
        assert (out / name).stat().st_size > 0
    saved = load_model(out / "model.gpom").model
    assert saved.updates_["fitted_scans"] == 3 and saved.updates_["updated_scans"] == 2
    saved.state_.forget()
    again = saved.grid(grid.extent, grid.resolution)
    np.testing.assert_allclose(grid.probability, again.probability, atol=1e-9)


def test_a_window_given_another_map_predicts_its_tiles_again(scans):
    a = GPOccupancyMap(**FAST).fit(scans[:4])
    b = GPOccupancyMap(**FAST).fit(scans[:6])  # the same tiles, other data
    window = LocalWindow(a, 7.0, 0.25)
    centre = np.array([0.3, -0.2])
    window.around(centre)
    before = window.predicted
    window.model = b  # as an explorer swaps in its refitted map
    _window_equals_grid(b, window, centre)
    assert window.predicted - before == len(window._blocks)
