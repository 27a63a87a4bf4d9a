"""sensing layer of the RSPT pipeline (see the package docstring): the sensing environment every caller steps (``sensing.py``) and the observations it gives (``observation.py``)."""
