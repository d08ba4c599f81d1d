"""Class files: gpom's layout and SemanticKITTI's semantic-kitti.yaml (BGR colours), the
learning map, and a table made from the labels alone."""

import numpy as np
import pytest

from gpom.errors import InputError
from gpom.io import ClassTable, read_class_file
from gpom.io.classes import default_palette

# A tiny file in the layout of SemanticKITTI's semantic-kitti.yaml (its keys, its BGR colours).
SEMANTIC_KITTI = """\
name: "kitti"
labels:
  0 : "unlabeled"
  1 : "outlier"
  10: "car"
  40: "road"
  252: "moving-car"
color_map: # bgr
  0 : [0, 0, 0]
  1 : [0, 0, 255]
  10: [245, 150, 100]
  40: [255, 0, 255]
  252: [245, 150, 100]
content:
  0: 0.018
  10: 0.04
learning_map:
  0 : 0     # "unlabeled"
  1 : 0     # "outlier" mapped to "unlabeled"
  10: 1     # "car"
  40: 2     # "road"
  252: 1    # "moving-car" mapped to "car"
learning_map_inv:
  0: 0
  1: 10
  2: 40
learning_ignore:
  0: True
  1: False
  2: False
split:
  train: [0, 1]
"""

GPOM = """\
classes:
  1: {name: ground, color: [128, 64, 128]}
  2: {name: tree, color: [0, 175, 0]}
  5: {name: building}
  7: wall
learning_map: {1: 1, 2: 2, 5: 3, 7: 3}
ignore: 0
"""


def test_semantic_kitti_yaml_as_it_comes(tmp_path):
    path = tmp_path / "semantic-kitti.yaml"
    path.write_text(SEMANTIC_KITTI)
    table = read_class_file(path)
    assert table.ids.tolist() == [0, 1, 10, 40, 252]
    assert table.names == ("unlabeled", "outlier", "car", "road", "moving-car")
    assert table.color(10).tolist() == [100, 150, 245]  # BGR in the file, RGB here
    assert table.color(1).tolist() == [255, 0, 0]
    assert table.colors.dtype == np.uint8
    assert table.ignore == 0 and table.learning_map_inv == {0: 0, 1: 10, 2: 40}
    labels = np.array([0, 1, 10, 40, 252, 10])
    assert table.map(labels).tolist() == [0, 0, 1, 2, 1, 1]
    with pytest.raises(InputError, match=r"2 labels with ids not in the learning_map \(99\)"):
        table.map(np.array([10, 99, 99]))
    assert table.map(np.array([10, 99]), unknown=table.ignore).tolist() == [1, 0]
    # without learning_ignore, training id 0 (unlabeled) is the ignored one
    path.write_text(SEMANTIC_KITTI.split("learning_ignore:")[0])
    assert read_class_file(path).ignore == 0


def test_gpom_class_file(tmp_path):
    path = tmp_path / "classes.yaml"
    path.write_text(GPOM)
    table = read_class_file(path)
    assert table.ids.tolist() == [1, 2, 5, 7]
    assert table.names == ("ground", "tree", "building", "wall")
    assert table.color(1).tolist() == [128, 64, 128]  # RGB as written
    assert table.color(5).tolist() == default_palette(4)[2].tolist()
    assert table.map(np.array([[1, 7], [5, 2]])).tolist() == [[1, 3], [3, 2]]
    assert table.ignore == 0 and table.name(7) == "wall"
    path.write_text("classes:\n  1: {name: a}\n  2: {name: b}\n")
    plain = read_class_file(path)
    assert plain.learning_map is None and plain.map(np.array([2, 1])).tolist() == [2, 1]
    with pytest.raises(InputError, match=r"not in the class table \(3\)"):
        plain.map(np.array([3]))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("classes:\n  1: {name: a, color: [1, 2]}\n", r"field classes\[1\]\.color: expected three"),
        (
            "classes:\n  1: {name: a, colour: [1, 2, 3]}\n",
            r"classes\[1\]: unknown keys \['colour'\]",
        ),
        ("classes:\n  x: {name: a}\n", r"field classes: key 'x': expected an integer id"),
        (
            "classes:\n  1: a\nlearning_map: {1: b}\n",
            r"field learning_map\[1\]: expected an integer",
        ),
        (
            "labels:\n  1: a\ncolor_map:\n  2: [0, 0, 0]\n",
            r"field color_map: no colour for label 1",
        ),
        ("labels:\n  1: a\n", r"field color_map: expected a mapping"),
        ("other: 1\n", r"neither gpom's class file"),
        ("classes: [\n", r"not a readable YAML file"),
    ],
)
def test_bad_class_files_name_the_file_and_field(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(InputError, match=r"bad\.yaml: .*" + match):
        read_class_file(path)
    with pytest.raises(InputError, match="no such class file"):
        read_class_file(tmp_path / "missing.yaml")


def test_a_table_from_the_labels_alone():
    table = ClassTable.from_labels(np.array([[5, 3], [5, 9]]))
    assert table.ids.tolist() == [3, 5, 9] and table.names == ("class 3", "class 5", "class 9")
    assert table.colors.shape == (3, 3) and len({tuple(c) for c in table.colors}) == 3
    np.testing.assert_array_equal(table.colors, default_palette(3))
    assert table.map(np.array([9, 3])).tolist() == [9, 3] and table.n_classes == 3
    with pytest.raises(InputError, match=r"ClassTable.names: 1 names for 2 ids"):
        ClassTable(np.array([1, 2]), ("a",), np.zeros((2, 3)))
    with pytest.raises(InputError, match=r"ClassTable.ids: repeated ids"):
        ClassTable(np.array([1, 1]), ("a", "b"), np.zeros((2, 3)))
