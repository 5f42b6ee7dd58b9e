"""Continuation of the hover orbit (a placeholder in the sweep branch, to be replaced)."""
