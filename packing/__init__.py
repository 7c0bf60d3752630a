"""Packed float layouts shared by the compiled kernels of every package (a leaf: imports nothing of ours)."""
