"""Pure analysis of states: arrays in, numbers out (physics.md §4–§6)."""

from .oedometer import coordination, void_ratio, wall_stresses

__all__ = ["coordination", "void_ratio", "wall_stresses"]
