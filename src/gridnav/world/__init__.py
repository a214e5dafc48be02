"""The world: maps, map files, the pure JAX env, masks, planners, the exact MDP check and the
Gymnasium adapter. Imports only ``gridnav.validation``."""
