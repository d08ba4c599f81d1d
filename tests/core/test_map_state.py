"""The map state's cache of fitted tile GPs."""

import numpy as np

from gpom.core.tiling import Tiling


def test_the_tile_cache_is_bounded_in_bytes(monkeypatch):
    import gpom.core.map_state as ms

    state = ms.MapState(Tiling(np.zeros(2), 2.0), 1.0, None, np.zeros(2), cache=10)
    monkeypatch.setattr(ms, "CACHE_BYTES", 100)
    for k in range(4):
        state.keep(np.array([k, 0]), f"gp{k}", nbytes=40)
    # 40 bytes each: two fit in 100, the least recently used went first
    assert state.cached(np.array([0, 0])) is None and state.cached(np.array([1, 0])) is None
    assert state.cached(np.array([3, 0])) == "gp3" and state._cached_bytes == 80
    state.keep(np.array([9, 0]), "big", nbytes=500)  # the newest stays, whatever its size
    assert state.cached(np.array([9, 0])) == "big" and len(state._gps) == 1
    state.forget()
    assert state._cached_bytes == 0


def test_make_exact_drops_the_kept_tiles_and_the_tolerance():
    import gpom.core.map_state as ms

    state = ms.MapState(Tiling(np.zeros(2), 2.0), 1.0, None, np.zeros(2), tolerance=0.5)
    state.keep(np.array([0, 0]), "gp", nbytes=40)
    assert state.cached(np.array([0, 0])) == "gp"
    state.make_exact()
    assert state.tolerance == 0.0 and state.cached(np.array([0, 0])) is None
    assert state._cached_bytes == 0
