"""The HAIL GUI: one web page to watch and command a run (``hail run CONFIG --gui``) or to play a
run log back (``hail replay RUN_DIR``).

``scene`` says what the map shows (geofence, ground nodes, the run's header); ``feed`` keeps what
changed for the page; ``access`` decides who may connect; ``server`` serves the page and its live
connection on the run's own loop. The server libraries are the ``gui`` extra: only ``server``
imports them.
"""

DEFAULT_PORT = 8470  # documented in docs/gui.md; a taken port falls back to the next free one
