"""The shelf family lives in :mod:`experiments.scenarios`; ``shelf(seed, n_objects)`` is kept for existing callers."""

from experiments.scenarios import (
    BOARD_TOPS,
    SHELF_DEPTH,
    SHELF_FRONT_X,
    SHELF_HALF_WIDTH,
    shelf_instance,
    shelf_statics,
)

shelf = shelf_instance

__all__ = ["shelf", "shelf_instance", "shelf_statics", "BOARD_TOPS", "SHELF_DEPTH", "SHELF_FRONT_X", "SHELF_HALF_WIDTH"]
