"""Point files of ``gpom query --points``: read x,y with or without a header, write predictions
that read back exactly; every bad value named by file, line and field."""

from __future__ import annotations

import gzip
import re

import numpy as np
import pytest

from gpom.errors import InputError
from gpom.io.points import read_points, write_point_predictions


def write(path, text):
    path.write_text(text)
    return path


def test_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    points = rng.normal(scale=10.0, size=(50, 2))
    points[0] = [0.1, -1e-300]  # shortest repr and a tiny value survive
    p, var = rng.uniform(size=50), rng.exponential(size=50)
    classes = rng.integers(0, 3, size=50).astype(np.int8)
    out = write_point_predictions(tmp_path / "pred.csv", points, p, var, classes)
    lines = out.read_text().splitlines()
    assert lines[0] == "x,y,p,variance,class" and len(lines) == 51
    assert lines[1].startswith("0.1,-1e-300,")
    np.testing.assert_array_equal(read_points(out), points)  # x, y of a predictions file
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(table[:, :2], points)
    np.testing.assert_array_equal(table[:, 2], p)
    np.testing.assert_array_equal(table[:, 3], var)
    np.testing.assert_array_equal(table[:, 4], classes)
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]  # no temporary left


def test_writer_checks_shapes(tmp_path):
    with pytest.raises(InputError, match="variance"):
        write_point_predictions(
            tmp_path / "p.csv", np.zeros((3, 2)), np.zeros(3), np.zeros(2), [0] * 3
        )
    assert not (tmp_path / "p.csv").exists()


def test_header_in_any_order_other_columns_ignored(tmp_path):
    path = write(
        tmp_path / "pts.csv",
        '# goals of the planner\n\nid, Y ,x,label\n1,2.5,-1,"a, b"\n  \n# more\n2,0,3e2,c\n',
    )
    np.testing.assert_array_equal(read_points(path), [[-1.0, 2.5], [300.0, 0.0]])


def test_headerless_two_columns_bom_and_gzip(tmp_path):
    path = write(tmp_path / "pts.csv", "\ufeff1.5,2\n# note\n-3, 4.25\n")
    np.testing.assert_array_equal(read_points(path), [[1.5, 2.0], [-3.0, 4.25]])
    zipped = tmp_path / "pts.csv.gz"
    zipped.write_bytes(gzip.compress(b"x,y\n1,2\n"))
    np.testing.assert_array_equal(read_points(zipped), [[1.0, 2.0]])


@pytest.mark.parametrize(
    "text, message",
    [
        ("x,y\n1,2\n\n# c\n3,abc\n", "pts.csv:5: field 'y': expected a number, got 'abc'"),
        ("y,x\n1,2\n3,\n", "pts.csv:3: field 'x': expected a number, got ''"),
        ("1,2\nfoo,3\n", "pts.csv:2: field 'x': expected a number, got 'foo'"),
        ("x,y\n1,nan\n", "pts.csv:2: field 'y': expected a finite number, got 'nan'"),
        ("x,y\ninf,1\n", "pts.csv:2: field 'x': expected a finite number, got 'inf'"),
        ("1,2\n3,-Infinity\n", "pts.csv:2: field 'y': expected a finite number, got '-Infinity'"),
        ("x,y\n1,2\n3\n", "pts.csv:3: expected 2 fields, got 1"),
        ("x,y,z\n1,2,3\n4,5\n", "pts.csv:3: expected 3 fields, got 2"),
        ("1,2,3\n", "pts.csv:1: expected a header line naming the columns x and y, or two"),
        ("x,y\n1,2\n1e308,0\n", "pts.csv:3: field 'x': 1e308 is beyond 1e+06 m of the map's"),
    ],
)
def test_bad_values_named_by_file_line_and_field(tmp_path, text, message):
    path = write(tmp_path / "pts.csv", text)
    with pytest.raises(InputError) as err:
        read_points(path)
    assert str(err.value).startswith(f"{tmp_path}/{message}")


@pytest.mark.parametrize(
    "text, message",
    [
        ("a,y\n1,2\n", "pts.csv:1: no column 'x' in the header (a, y)"),
        ("# c\nx,lat\n1,2\n", "pts.csv:2: no column 'y' in the header (x, lat)"),
        ("x,y,x\n1,2,3\n", "pts.csv:1: column 'x' appears twice"),
    ],
)
def test_missing_column(tmp_path, text, message):
    path = write(tmp_path / "pts.csv", text)
    with pytest.raises(InputError, match=re.escape(f"{tmp_path}/{message}")):
        read_points(path)


@pytest.mark.parametrize("text", ["", "# nothing\n\n", "x,y\n"])
def test_no_points(tmp_path, text):
    with pytest.raises(InputError, match=r"pts\.csv: no points"):
        read_points(write(tmp_path / "pts.csv", text))


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"nope\.csv: no such file"):
        read_points(tmp_path / "nope.csv")


def test_3d_points_read_and_write_with_z(tmp_path):
    from gpom.io.points import read_points, write_point_predictions

    path = tmp_path / "pts.csv"
    path.write_text("z,x,y,label\n1.5,0.25,2,a\n-1,3,4e-1,b\n")
    pts = read_points(path, dim=3)
    np.testing.assert_array_equal(pts, [[0.25, 2.0, 1.5], [3.0, 0.4, -1.0]])
    with pytest.raises(InputError, match=r"pts2\.csv:1: .*three columns x,y,z; got 2 numbers"):
        (tmp_path / "pts2.csv").write_text("1,2\n")
        read_points(tmp_path / "pts2.csv", dim=3)
    out = write_point_predictions(
        tmp_path / "o.csv", pts, np.array([0.1, 0.9]), np.array([1.0, 2.0]), np.array([0, 1])
    )
    lines = out.read_text().splitlines()
    assert lines[0] == "x,y,z,p,variance,class" and lines[1] == "0.25,2.0,1.5,0.1,1.0,0"


def test_a_semantic_map_s_columns(tmp_path):
    from gpom.io.points import PointSemantics

    points = np.array([[0.5, 1.0], [2.0, -1.0]])
    proba = np.array([[0.9, 0.06, 0.04], [0.1, 0.1, 0.8]])
    semantic = PointSemantics(np.array([3, 12]), proba, np.array([0, 2]), np.array([0.4, 0.6]))
    path = write_point_predictions(
        tmp_path / "s.csv", points, 1.0 - proba[:, 0], np.ones(2), np.array([0, 1]), semantic
    )
    lines = path.read_text().splitlines()
    assert lines[0] == "x,y,p,variance,class,p_free,p_3,p_12,label,entropy"
    values = [float(v) for v in lines[2].split(",")]
    assert values[5:] == [0.1, 0.1, 0.8, 2.0, 0.6]  # exact: shortest round-trip text
    bad = PointSemantics(np.array([3]), proba, np.array([0, 2]), np.array([0.4, 0.6]))
    with pytest.raises(InputError, match=r"proba: expected shape \(2, 2\)"):
        write_point_predictions(tmp_path / "b.csv", points, proba[:, 0], np.ones(2), [0, 1], bad)
