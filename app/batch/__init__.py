"""Many flights at once: sweeps, Monte Carlo and the gain tuner, on the local engine or a Dask cluster."""
