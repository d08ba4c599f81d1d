"""The exploration benchmark: its targets from hand-made runs, a short real run that resumes."""

import json
import math

import pytest

import gpom.bench.explore as bench
from gpom.bench.explore import (
    explore_targets,
    format_explore,
    parse_seeds,
    run_explore_bench,
)
from gpom.errors import InputError


def _rec(gp: float | None, grid: float | None, decision: float = 0.5, collisions: int = 0):
    """A run whose trajectory reaches 90 % after ``gp`` metres on the GP map and ``grid`` on
    the grid (None: never)."""
    return {
        "summary": {
            "decision_seconds_median": decision,
            "decision_seconds_max": 2 * decision,
            "update_seconds_median": 0.01,
            "collisions": collisions,
        },
        "run_seconds": 1.0,
        "scores": {
            k: {"metres_to": {"0.8": v, "0.9": v}, "metres": [0.0, 100.0], "correct": [0.1, 0.9]}
            for k, v in (("gp", gp), ("grid", grid))
        },
    }


def _doc():
    # world 0: gp-variance 40 m against the baselines' 50 / 60 / never: a win, saving 20 %
    # world 1: 70 m against frontier's 60: no win, saving -1/6
    # world 2: frontier never (counts as the 100 m budget), gp-variance 50: a win, saving 50 %
    # world 3: neither reaches 90 %: left out of the saving, counted
    worlds = {}
    for seed, (gp, front, mi) in enumerate(
        [(40, 50, 60), (70, 60, 80), (50, None, 90), (None,) * 3]
    ):
        worlds[str(seed)] = {
            "gp-variance": _rec(gp, None, decision=1.5),
            "gp-mi": _rec(None, None, decision=2.5, collisions=0),
            "grid-frontier": _rec(None, front, decision=0.01),
            "grid-mi": _rec(None, mi, decision=0.02, collisions=1),
            "random-frontier": _rec(None, None, decision=0.01),
        }
    return {"worlds": worlds, "config": {"budget_m": 100.0}, "machine": "test"}


def test_targets_count_wins_and_the_median_saving_against_nearest_frontier():
    t = explore_targets(_doc())
    v = t["policies"]["gp-variance"]
    assert v["worlds"] == 4 and v["fewer_metres_than_every_baseline"] == 2
    assert v["worlds_neither_reached"] == 1
    assert v["median_saving_vs_frontier"] == pytest.approx(0.2)  # of 0.2, -1/6 and 0.5
    mi = t["policies"]["gp-mi"]
    assert mi["fewer_metres_than_every_baseline"] == 0
    assert math.isinf(mi["median_saving_vs_frontier"]) and mi["worlds_neither_reached"] == 2
    assert t["decision_seconds"]["gp-variance"] == {"median": 1.5, "max": 3.0}
    assert t["collisions"] == 4
    text = format_explore(_doc())
    assert "gp-variance: fewer metres than every grid baseline in 2 of 4 worlds" in text
    assert "median saving against grid-frontier 20%" in text
    assert "collisions: 4 (target 0)" in text


def test_seeds_parse_ranges_and_lists():
    assert parse_seeds("0-3,7") == [0, 1, 2, 3, 7]
    assert parse_seeds("5") == [5]


def test_a_short_run_keeps_each_world_and_resumes(tmp_path, monkeypatch):
    path = tmp_path / "explore.json"
    policies = ["grid-frontier", "random-frontier"]
    doc = run_explore_bench([0], policies, budget=4.0, every=2.0, json_path=path, progress=None)
    saved = json.loads(path.read_text())
    assert saved["worlds"]["0"].keys() == set(policies) == doc["worlds"]["0"].keys()
    run = saved["worlds"]["0"]["grid-frontier"]
    assert 0 < run["summary"]["metres"] <= 4.0 + 0.5 and run["summary"]["collisions"] == 0
    assert set(run["scores"]) == {"gp", "grid"}
    assert saved["config"]["budget_m"] == 4.0

    def refuse(*args, **kwargs):
        raise AssertionError("a world already in the file was run again")

    monkeypatch.setattr(bench, "run_world", refuse)
    again = run_explore_bench([0], policies, budget=4.0, every=2.0, json_path=path, progress=None)
    assert again["worlds"] == saved["worlds"]
    with pytest.raises(InputError, match="run with other config"):  # never mixed settings
        run_explore_bench([1], policies, budget=6.0, every=2.0, json_path=path, progress=None)
    with pytest.raises(InputError, match="unknown"):
        run_explore_bench([0], ["nope"], json_path=path, progress=None)


def test_the_paths_figure_draws_each_policy_on_its_own_map(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    import gpom.explore.loop as loop

    drawn = []

    original = loop.explore

    def recording(world, policy, config, seed):
        run = original(world, policy, config, seed=seed)
        drawn.append((policy, run.model))
        return run

    monkeypatch.setattr(loop, "explore", recording)
    doc = {"worlds": {"0": {"grid-frontier": {"scores": {"grid": {"metres_to": {"0.8": 1.5}}}}}}}
    path = bench.paths_figure(
        0, ["gp-variance", "grid-frontier"], tmp_path / "paths.png", budget=2.0, doc=doc
    )
    assert path.exists() and path.stat().st_size > 10_000
    assert [p for p, _ in drawn] == ["gp-variance", "grid-frontier"]
    gp = drawn[0][1]
    assert gp.state_.tolerance == 0.0  # the GP map drawn with every changed tile refitted
