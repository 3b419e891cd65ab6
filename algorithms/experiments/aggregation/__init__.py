"""``hail experiment aggregation``."""
