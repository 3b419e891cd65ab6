"""Swarm algorithms written against ``hail``'s mobility agent only."""
