"""The physics in MuJoCo: quasi-steady air loads (numpy reference and the compiled C
backend), the exact wing drive, the process-global mjcb_* registry, the per-model handler,
the divergence guard and the Simulator that owns MjModel/MjData.
"""
