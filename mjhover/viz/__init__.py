"""Presentation: offscreen frames and videos, matplotlib figures, plain-text tables and
MuJoCo's interactive viewer.
"""
