"""Offline at fleet scale: the vectorised replay, columnar outputs, replay on a Dask cluster."""
