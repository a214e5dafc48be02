"""What the on-device map families accept (plain Python, no JAX: the CLI's parser reads it).

:mod:`gridnav.world.procgen` draws the maps; this module names the families, the sizes and the
placements it takes, and checks them at the boundary.
"""

from __future__ import annotations

FAMILIES = ("random", "maze", "rooms", "trap")
MIN_SIZE, MAX_SIZE = 8, 32
PLACEMENTS = ("family", "random")


def check_sizes(sizes) -> tuple[int, ...]:
    """``sizes`` (ints or a comma text) as a tuple, each in [MIN_SIZE, MAX_SIZE]."""
    if isinstance(sizes, str):
        parts = [s.strip() for s in sizes.split(",") if s.strip()]
    else:
        parts = list(sizes) if isinstance(sizes, list | tuple) else [sizes]
    out = []
    for s in parts:
        try:
            value = int(s)
        except (TypeError, ValueError):
            value = None
        if value is None or isinstance(s, bool) or not MIN_SIZE <= value <= MAX_SIZE:
            raise ValueError(
                f"sizes: got {s!r}, allowed integers in [{MIN_SIZE}, {MAX_SIZE}] (e.g. 10,20)"
            )
        out.append(value)
    if not out:
        raise ValueError(f"sizes: got {sizes!r}, allowed at least one size (e.g. 10,20)")
    return tuple(out)


def check_families(families) -> tuple[str, ...]:
    """``families`` ("all", a comma text or names) as a tuple of names of :data:`FAMILIES`."""
    from gridnav.validation import choice

    if isinstance(families, str):
        if families.strip() == "all":
            return FAMILIES
        families = [f.strip() for f in families.split(",") if f.strip()]
    out = tuple(choice("families", f, FAMILIES) for f in families)
    if not out:
        raise ValueError("families: got none, allowed 'all' or names of " + ", ".join(FAMILIES))
    return out
