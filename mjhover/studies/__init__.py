"""Parameter studies built of analysed points: one point's record, sweeps on a process pool or
Ray, continuation of the hover orbit with located stability changes, and the calibration
of quasi-steady corrections against CFD.
"""
