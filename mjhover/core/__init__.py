"""Core: units (mm, mg, ms), the error family and exit codes, atomic files and JSON, and the
OpenGL backend choice. Imports nothing else of mjhover.
"""
