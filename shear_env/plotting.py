"""The field drawings, kept importable here: they live in ``core.plotting`` (the lowest layer,
so that ``shearband``'s figures need neither Gymnasium nor torch)."""

from core.plotting import density_map, draw_band, pyplot

__all__ = ["density_map", "draw_band", "pyplot"]
