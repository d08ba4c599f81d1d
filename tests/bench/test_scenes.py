"""The benchmark's plumbing on a tiny scene (no timing assertions: speed is not a test)."""

import json

import numpy as np
import pytest

from gpom.bench import scenes as benchmark
from gpom.core.gp import LocalGP
from gpom.core.mapper import GPOccupancyMap
from gpom.kernels import SquaredExponentialKernel
from scenes import room_scans


@pytest.fixture
def tiny_scene(monkeypatch):
    scene = benchmark.Scene("room", 0.5, lambda: (room_scans(n_poses=2), (-4, -4, 4, 4)))
    monkeypatch.setitem(benchmark.SCENES, "room", scene)
    return scene


def test_benchmark_json_shape(tiny_scene, tmp_path):
    out = tmp_path / "bench.json"
    result = benchmark.run_benchmark(["room"], out, naive_sample=10)
    saved = json.loads(out.read_text())
    assert saved == json.loads(json.dumps(result))
    s = saved["scenes"][0]
    assert s["scene"] == "room" and s["cells"] == 256
    for method in ("gpom", "grid", "naive"):
        assert s[method]["seconds"] > 0 and s[method]["peak_mb"] >= 0
    assert s["naive"]["extrapolated"] is True
    assert s["gpom_over_grid"] == pytest.approx(s["gpom"]["seconds"] / s["grid"]["seconds"])
    assert "naive/gpom" in benchmark.format_table(result)
    with pytest.raises(Exception, match="unknown"):
        benchmark.run_benchmark(["nowhere"])


def test_naive_per_cell_is_one_gp_per_point():
    # with a margin covering everything and a stationary kernel, every per-cell GP is the global GP
    kernel = SquaredExponentialKernel(1.0, 0.7)
    m = GPOccupancyMap(
        kernel, noise=0.3, optimize=False, margin=50.0, max_points=100_000, free_spacing=0.8
    ).fit(room_scans())
    X = np.random.default_rng(0).uniform(-3, 3, size=(5, 2))
    mean, var = benchmark.naive_per_cell(m, X)
    t = m.training_
    ref_mean, ref_var = LocalGP(kernel, 0.3).fit(t.mean, t.cov, t.y).predict(X)
    np.testing.assert_allclose(mean, ref_mean, atol=1e-9)
    np.testing.assert_allclose(var, ref_var, atol=1e-9)


def test_scenes_and_their_extras(tiny_scene, monkeypatch):
    assert benchmark.available(benchmark.SCENES["street"])
    missing = benchmark.Scene("far", 1.0, lambda: None, needs="no_such_module_here")
    assert not benchmark.available(missing)
    monkeypatch.setattr(benchmark, "SCENES", {"room": tiny_scene, "far": missing})
    result = benchmark.run_benchmark(naive_sample=5, workers=2)  # default: the available ones
    assert [s["scene"] for s in result["scenes"]] == ["room"]
    assert result["scenes"][0]["gpom"]["workers"] == 2
