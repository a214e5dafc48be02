"""gridnav: reinforcement-learning robot navigation on grids.

``import gridnav`` stays light (no JAX, no matplotlib); heavy modules load when used.
"""

__version__ = "0.1.0"
