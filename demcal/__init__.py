"""demcal's calibration core: curves, the R2 objective, annealing, presets.

Nothing in this package knows about HTTP, SQL or processes; a simulator is
any callable that turns microparameters into triaxial curves.
"""
