"""Formation change planning (thesis chapter 4.4-4.6): safe straight-line steps from starts to targets.

A pure library: numpy, scipy and numba only; it imports neither `sim` nor `flightstack`. Positions are in
K_E (metres, z up), times in seconds.
"""
