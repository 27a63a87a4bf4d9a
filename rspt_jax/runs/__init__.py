"""runs layer of the RSPT pipeline (see the package docstring): run folders, checkpoints, exports, seeds and the train command."""
