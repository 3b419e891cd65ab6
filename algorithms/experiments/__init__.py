"""Experiments: sweeps of an algorithm's runs compared with its analysis and the published figures.

One package per experiment, beside the algorithm it exercises (``hail_algorithms.<name>`` is the
algorithm, ``hail_algorithms.experiments.<name>`` its experiment), each with the same parts:
``experiment`` (the command: ``main(argv)``, registered under the ``hail.experiments`` entry point, so
``hail experiment <name> ...`` runs it), ``scenarios`` (one run's configuration), ``presets`` (the
paper's rows, from a packaged copy of its tables), ``report`` (statistics, table and JSON), and what
else the experiment needs (fidelity ``profiles``, a ``plot``).
"""
