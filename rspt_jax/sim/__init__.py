"""sim stage of the RSPT pipeline (see the package docstring)."""
