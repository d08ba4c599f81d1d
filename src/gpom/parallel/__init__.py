"""Queries of a fitted map run tile by tile (:mod:`~gpom.parallel.tile_query`), on a backend
(:mod:`~gpom.parallel.backends`: serial, processes, Dask), finished tiles kept in a resumable
store (:mod:`~gpom.parallel.tile_store`)."""
