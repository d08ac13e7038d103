"""Sweeps over scenarios: the sweep file, sampling, and the chunked local/Dask runner with resume."""
