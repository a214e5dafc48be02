"""The figures' house style: the Okabe-Ito colour-blind-safe palette, a fixed colour per
method (:func:`method_color`, the one place a method's colour is looked up) and the
matplotlib settings every figure is drawn with (``STYLE``, ``DPI``)."""

from __future__ import annotations

from gridnav.analysis.stats import TURN_AWARE_SUFFIX

# Okabe & Ito (2008) palette, with its grey for the random baseline.
OKABE_ITO = {
    "black": "#000000",
    "orange": "#E69F00",
    "sky_blue": "#56B4E9",
    "bluish_green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "reddish_purple": "#CC79A7",
    "grey": "#999999",
}
PLANNER_COLORS = {
    "astar": OKABE_ITO["black"],
    "fewest_turns": OKABE_ITO["reddish_purple"],
    "sensing": "#5A5A5A",
}
"""The planners' colours (a learner's is its registry record's ``color``)."""
_SPARE_COLORS = (OKABE_ITO["orange"], OKABE_ITO["sky_blue"], OKABE_ITO["yellow"])
OBSTACLE_COLOR = "#4D4D4D"
MARKER_COLOR = OKABE_ITO["yellow"]

STYLE = {
    "font.family": "DejaVu Sans",
    "font.size": 9,
    "axes.titlesize": 9.5,
    "axes.labelsize": 9,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "legend.fontsize": 8,
    "legend.frameon": False,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.color": "#DDDDDD",
    "grid.linewidth": 0.6,
    "axes.axisbelow": True,
    "lines.linewidth": 1.6,
    "figure.dpi": 150,
    "savefig.dpi": 150,
    "svg.hashsalt": "gridnav",
    "svg.fonttype": "path",
    "path.simplify": True,
}
DPI = 150


def method_color(method: str) -> str:
    """The fixed colour of a method (unknown methods get a spare palette colour, stably)."""
    from gridnav.agents.registry import learner, learner_names

    if method in learner_names():
        return learner(method).color
    if method in PLANNER_COLORS:
        return PLANNER_COLORS[method]
    if method.endswith(TURN_AWARE_SUFFIX):  # the plain learner's hue, darker
        base = method_color(method[: -len(TURN_AWARE_SUFFIX)]).lstrip("#")
        return "#" + "".join(f"{int(int(base[i : i + 2], 16) * 0.6):02x}" for i in (0, 2, 4))
    return _SPARE_COLORS[sum(method.encode()) % len(_SPARE_COLORS)]
