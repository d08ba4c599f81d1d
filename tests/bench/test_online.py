"""The online benchmark's plumbing on a tiny log (no timing assertions: speed is not a test)."""

import json


def test_online_benchmark_replays_a_log_and_times_it(tmp_path):
    from gpom.bench.online import format_online, run_online, thin_beams
    from gpom.io import read_log
    from tiny_logs import write_room_carmen

    path = write_room_carmen(tmp_path / "room.log", n_poses=8, n_beams=40)
    assert {s.n_beams for s in thin_beams(read_log(path), 20).scans} == {20}
    fast = dict(optimize=False, max_points=60, n_restarts=0, free_spacing=0.6)
    out = tmp_path / "online.json"
    r = run_online(
        path,
        beams=20,
        every=2.0,
        window=4.0,
        resolution=0.5,
        fit_scans=3,
        exact_scans=3,
        workers=1,
        model=fast,
        json_path=out,
    )
    assert json.loads(out.read_text()) == json.loads(json.dumps(r))
    assert r["beams"] == 20 and r["scans"] == 8 and r["fit_scans"] == 3
    assert r["update"]["n"] == r["window"]["n"] == 5 and r["window_exact"]["scans"] == 3
    assert r["realtime_factor"] > 0 and r["growth"][-1][0] == 8
    assert r["octomap"] is None or r["octomap"]["seconds"] > 0
    assert "real-time factor" in format_online(r)
