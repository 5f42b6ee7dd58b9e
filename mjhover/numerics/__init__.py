"""Generic numerics that know no insect: Floquet analysis of any period map, the
Newton-Broyden solver, crossing events and central-difference Jacobians.
"""
