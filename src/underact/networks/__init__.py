"""Neural approximators of the unknown dynamics (eq. 11-13)."""

from .rbf import RBFNetwork, grid_centers

__all__ = ["RBFNetwork", "grid_centers"]
