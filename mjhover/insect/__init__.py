"""The insect as geometry and motion: prescribed wing kinematics, the beta planform and wing
mass, the MJCF model (dm_control.mjcf) and Sun's body-state convention.
"""
