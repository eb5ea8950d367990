"""Calibrating the cell: the wrist camera's hand-eye pose, and the belt's plane and direction.

Both run the same way in the twin and on the real cell (through the World interfaces), and both write
their result into the cell's TOML (:mod:`beltgrasp.calibration.cell_toml`), where every stage reads it.
"""
