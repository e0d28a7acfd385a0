"""Distributed Dask sweeps into Zarr (DESIGN section 7); filled by a later issue."""
