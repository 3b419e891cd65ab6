"""``hail experiment stigmergy``: the paper's Tables I and II for stigmergic data ferrying
(``hail_algorithms.stigmergy``), swept over seeds on the simulator."""

from .experiment import main

__all__ = ["main"]
