"""Pure analysis of states: arrays in, numbers out (docs/model.md §4–§6)."""

from .fabric import (
    contact_angles,
    fabric_fits,
    fit_abs_tangential_rose,
    fit_normal_ellipse,
    fit_tangential_rose,
    polar_histogram,
)
from .fractal import fractal_fit
from .gsd import gsd
from .k0 import k0_eq9_quadrature, k0_eq10, k0_eq10_abs
from .oedometer import coordination, void_ratio, wall_stresses
from .stress import love_weber_stress

__all__ = [
    "coordination",
    "void_ratio",
    "wall_stresses",
    "contact_angles",
    "polar_histogram",
    "fit_normal_ellipse",
    "fit_tangential_rose",
    "fit_abs_tangential_rose",
    "fabric_fits",
    "k0_eq10",
    "k0_eq10_abs",
    "k0_eq9_quadrature",
    "love_weber_stress",
    "gsd",
    "fractal_fit",
]
