"""Offline mu-synthesis design of section 2.5: plants, D-K iteration, reduction, discretisation.

Only this package imports `control` and `slycot` (the `design` extra); the on-board runtime is
`flightstack/control/mu.py`, which reads the shipped `mu_controllers.json`.
"""
