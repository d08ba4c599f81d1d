"""Settings of gpom map / query: defaults, YAML file, flags; errors name file, line and key."""

from __future__ import annotations

import inspect

import pytest

from gpom.config import (
    MapConfig,
    ModelSettings,
    QueryConfig,
    dump_config,
    load_yaml,
    options_table,
    resolve,
    to_dict,
    validate,
)
from gpom.core.mapper import GPOccupancyMap, default_kernel
from gpom.errors import InputError

yaml = pytest.importorskip("yaml")


def test_model_defaults_are_the_mappers():
    defaults = {
        k: p.default
        for k, p in inspect.signature(GPOccupancyMap.__init__).parameters.items()
        if p.default is not inspect.Parameter.empty
    }
    kwargs = ModelSettings().mapper_kwargs()
    # the mapper's kernel None is default_kernel(): the NN kernel with its bias fixed at 10
    assert defaults["kernel"] is None
    assert vars(kwargs["kernel"]) == vars(default_kernel())
    assert kwargs["kernel"].bias_bounds == "fixed" and kwargs["kernel"].bias == 10.0
    for key, value in kwargs.items():
        if key == "kernel":
            continue
        expected = defaults[key]
        assert (tuple(value) if isinstance(value, list) else value) == expected, key
    # every mapper keyword that shapes the map has a setting (thresholds are MapConfig's; the
    # fit's processes, n_jobs, come from MapConfig.workers and do not shape it)
    unset = {"noise_bounds", "free_threshold", "occupied_threshold", "n_jobs"}
    assert set(defaults) - set(kwargs) <= unset
    assert MapConfig().thresholds == (defaults["free_threshold"], defaults["occupied_threshold"])


def test_layers_defaults_file_flags(tmp_path):
    path = tmp_path / "run.yaml"
    path.write_text(
        "resolution: 0.05\n"
        "region: [0, 0, 4, 3]\n"
        "model:\n  tile_size: 3\n  max_points: 1e3\n"  # YAML 1.1 reads 1e3 as text: accepted
        "model.seed: 7\n"
        "reader:\n  scan_topic: /scan\n"
        "log: data/run.g2o\n"
    )
    file = load_yaml(path, MapConfig)
    assert file["model.tile_size"] == (3, f"{path}:4")
    flags = {"resolution": ("0.2", "--resolution"), "thresholds": ("0.25,0.75", "--thresholds")}
    c = resolve(MapConfig, file, flags)
    assert c.resolution == 0.2  # the flag wins over the file
    assert c.region == (0.0, 0.0, 4.0, 3.0) and c.thresholds == (0.25, 0.75)
    assert c.model.tile_size == 3.0 and c.model.max_points == 1000 and c.model.seed == 7
    assert c.model.margin == 1.0  # untouched default
    assert c.reader == {"scan_topic": "/scan"}
    assert c.log == str((tmp_path / "data" / "run.g2o").resolve())  # relative to the file


def test_dump_and_load_round_trip(tmp_path):
    c = resolve(
        MapConfig,
        {"model.kernel": ("squared_exponential", "x"), "outputs": ("npz,map_server", "x")},
    )
    c.sensor.range_std = 0.03
    dump_config(c, tmp_path / "config.yaml", header="a header\nof two lines")
    text = (tmp_path / "config.yaml").read_text()
    assert text.startswith("# a header\n# of two lines\n")
    back = resolve(MapConfig, load_yaml(tmp_path / "config.yaml", MapConfig))
    assert back == c and to_dict(back) == to_dict(c)
    q = resolve(QueryConfig, {"resolution": ("0.05", "--resolution")})
    dump_config(q, tmp_path / "q.yaml")
    assert resolve(QueryConfig, load_yaml(tmp_path / "q.yaml", QueryConfig)) == q


@pytest.mark.parametrize(
    "text, message",
    [
        ("resolutoin: 1", r"run.yaml:2: unknown key 'resolutoin' \(did you mean 'resolution'\?\)"),
        ("model:\n  tile_sise: 2", r"run.yaml:3: unknown key 'model.tile_sise'"),
        (
            "model.tile_size: abc",
            r"run.yaml:2: key 'model.tile_size': expected a number, got 'abc'",
        ),
        ("model: 3", r"run.yaml:2: key 'model' is a section"),
        ("region: [1, 2]", r"run.yaml:2: key 'region': need 4 numbers x0,y0,x1,y1"),
        ("region: [1, 2, 0, 3]", r"run.yaml:2: key 'region': need x0 < x1"),
        ("thresholds: [0.8, 0.2]", r"run.yaml:2: key 'thresholds': need 0 <= free < occupied"),
        ("poses: slam", r"run.yaml:2: key 'poses': expected one of given, odometry, corrected"),
        ("workers: 2.5", r"run.yaml:2: key 'workers': expected an integer"),
        ("workers: 0", r"run.yaml:2: key 'workers': must be >= 1"),
        ("outputs: [png]", r"run.yaml:2: key 'outputs': each must be one of"),
        ("save_model: maybe", r"run.yaml:2: key 'save_model': expected true or false"),
        ("resolution: .inf", r"run.yaml:2: key 'resolution': expected a finite number"),
        ("reader: 3", r"run.yaml:2: key 'reader': expected a mapping"),
        ("a: [1", r"run.yaml:3: not valid YAML"),
        ("- 1", r"run.yaml:2: not valid YAML"),
    ],
)
def test_file_errors_name_file_line_and_key(tmp_path, text, message):
    path = tmp_path / "run.yaml"
    path.write_text("log: x.g2o\n" + text + "\n")
    with pytest.raises(InputError, match=message):
        resolve(MapConfig, load_yaml(path, MapConfig))


def test_flag_errors_name_the_flag(tmp_path):
    with pytest.raises(InputError, match=r"--region: key 'region': need 4 numbers"):
        resolve(MapConfig, {"region": ("1,2,3", "--region")})
    with pytest.raises(InputError, match=r"--set model.margn: unknown key 'model.margn'"):
        resolve(MapConfig, {"model.margn": ("1", "--set model.margn")})
    with pytest.raises(InputError, match=r"is a section"):
        resolve(MapConfig, {"model": ("1", "--set model")})
    (tmp_path / "empty.yaml").write_text("")
    assert resolve(MapConfig, load_yaml(tmp_path / "empty.yaml", MapConfig)) == MapConfig()
    (tmp_path / "list.yaml").write_text("[1, 2]\n")
    with pytest.raises(InputError, match=r"list.yaml:1: expected a mapping"):
        load_yaml(tmp_path / "list.yaml", MapConfig)
    with pytest.raises(InputError, match=r"cannot read"):
        load_yaml(tmp_path / "missing.yaml", MapConfig)


def test_validate_python_built_settings():
    c = MapConfig(resolution=1, thresholds=[0.1, 0.9])
    validate(c)
    assert c.resolution == 1.0 and c.thresholds == (0.1, 0.9)
    with pytest.raises(InputError, match=r"MapConfig: key 'model.max_points': must be >= 2"):
        validate(MapConfig(model=ModelSettings(max_points=1)))


def test_options_table_lists_every_key():
    table = options_table(MapConfig)
    for key in ("resolution", "model.tile_size", "sensor.range_std", "odometry_noise.trans"):
        assert f"| `{key}` |" in table
    assert "`--resolution`" in table and "`0.1`" in table


def test_manual_options_table_is_current():
    from pathlib import Path

    from gpom.config import MapConfig, options_table

    page = Path(__file__).resolve().parents[1] / "docs" / "guide" / "options.md"
    if not page.is_file():
        pytest.skip("no manual next to the tests (installed package)")
    assert options_table(MapConfig).strip() in page.read_text(), (
        "docs/guide/options.md: paste gpom.config.options_table(MapConfig) over its table"
    )


def test_hold_out_protocols_are_the_evaluations():
    from gpom import evaluation
    from gpom.config import HOLD_OUT_PROTOCOLS

    assert HOLD_OUT_PROTOCOLS == evaluation.HOLD_OUT_PROTOCOLS
    assert MapConfig().hold_out_protocol == evaluation.HOLD_OUT_PROTOCOLS[0]


def test_allow_pickle_comes_from_the_command_line_only(tmp_path):
    # a configuration file from someone else must not let their pickle run code here
    c = resolve(MapConfig, {"allow_pickle": ("true", "--allow-pickle")})
    assert c.allow_pickle is True
    dump_config(c, tmp_path / "config.yaml")
    assert "allow_pickle" not in (tmp_path / "config.yaml").read_text()
    assert resolve(MapConfig, load_yaml(tmp_path / "config.yaml", MapConfig)).allow_pickle is False
    (tmp_path / "bad.yaml").write_text("resolution: 0.1\nallow_pickle: true\n")
    with pytest.raises(InputError, match=r"bad.yaml:2: key 'allow_pickle' .*command line only"):
        load_yaml(tmp_path / "bad.yaml", MapConfig)
