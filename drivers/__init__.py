"""Vehicle drivers shipped with HAIL."""
