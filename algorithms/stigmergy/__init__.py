"""Stigmergic data ferrying (section III of the paper): ferries traverse the polygon
of user nodes, set their speed from the pheromone each user broadcasts, and carry
data between users (store-carry-forward)."""

from .algorithm import Stigmergy, StigmergyParams

__all__ = ["Stigmergy", "StigmergyParams"]
