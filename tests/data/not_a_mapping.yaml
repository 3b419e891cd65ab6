# A list, not a mapping.
- world
- vehicles
