"""Aggregation-based data ferrying (section IV of the paper): every vehicle is held at its user node's
vertex by a potential field; pairs on adjacent vertices meet at secret, scheduled points on the edge's
ellipsoid to swap their data (store-carry-forward), and return. No coordination message is ever sent."""

from .algorithm import Aggregation, AggregationParams

__all__ = ["Aggregation", "AggregationParams"]
