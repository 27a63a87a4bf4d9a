"""bench layer of the RSPT pipeline (see the package docstring): the benchmark, its roofline floors and profiles."""
