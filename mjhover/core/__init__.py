"""Core: units (mm, mg, ms), the error family and exit codes, atomic files and JSON, the
OpenGL backend choice, and (:mod:`mjhover.core.privates`) the only uses of other libraries'
private names. Imports nothing else of mjhover.
"""
