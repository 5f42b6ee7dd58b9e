"""Learning hover control: the hover task, the Gymnasium env and its native vector env, the
dm_control environment, the periodic LQR baseline and the registered Gymnasium ids.
"""
