"""The tile store: a stopped query resumes from the tiles it left on disk and gives the same
grid; tiles of another query, or damaged ones, are not taken up."""

from __future__ import annotations

import pytest

from gpom.parallel.tile_query import predict_grid
from gpom.parallel.tile_store import TileStore, model_digest, stored_tiles
from tile_fixtures import BOUNDS, assert_same, fit_room_model


@pytest.fixture(scope="module")
def model():
    return fit_room_model()


def test_a_stopped_query_resumes_bit_for_bit(model, tmp_path):
    whole = predict_grid(model, BOUNDS, 0.5)
    n = whole.info["tiles"]
    calls = []

    def stop_after_five(stage, done, total):
        calls.append(done)
        if done == 5:
            raise KeyboardInterrupt

    tiles = tmp_path / "tiles"
    with pytest.raises(KeyboardInterrupt):
        predict_grid(model, BOUNDS, 0.5, tile_dir=tiles, progress=stop_after_five)
    assert stored_tiles(tiles) == 5
    with (tiles / "tiles.bin").open("ab") as fh:  # a kill in the middle of a tile's record
        fh.write(b"GPT1" + b"\x00" * 20)
    seen = []
    resumed = predict_grid(
        model, BOUNDS, 0.5, tile_dir=tiles, keep_tiles=False, progress=lambda *a: seen.append(a)
    )
    assert seen[0] == ("tiles", 5, n) and seen[-1] == ("tiles", n, n)
    assert resumed.info["reused"] == 5 and resumed.info["computed"] == n - 5
    assert_same(whole, resumed)
    assert not tiles.exists()  # keep_tiles=False cleans up


def test_store_forgets_tiles_of_another_query(model, tmp_path):
    tiles = tmp_path / "tiles"
    n = predict_grid(model, BOUNDS, 0.5, tile_dir=tiles).info["tiles"]
    assert len(TileStore(tiles, "another query")) == 0  # another key empties the store
    g = predict_grid(model, BOUNDS, 0.5, tile_dir=tiles)
    assert g.info["reused"] == 0
    g = predict_grid(model, BOUNDS, 0.5, tile_dir=tiles)
    assert g.info["reused"] == n
    # a damaged tile is computed again, and so are the ones after it in the file
    data = bytearray((tiles / "tiles.bin").read_bytes())
    data[-9] ^= 0xFF  # in the last tile's variance: its checksum fails
    (tiles / "tiles.bin").write_bytes(bytes(data))
    g2 = predict_grid(model, BOUNDS, 0.5, tile_dir=tiles)
    assert g2.info["reused"] == n - 1 and stored_tiles(tiles) == n
    assert_same(g, g2)
    assert model_digest(model) == model_digest(model)
