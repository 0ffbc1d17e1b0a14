"""Compiled (numba) kernels: the single implementation of the model, the plants, the laws and the metrics."""
