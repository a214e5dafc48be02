"""The paper's figures, drawn from a run folder (matplotlib, Agg; imported inside functions).

Every figure is written twice, ``NAME.png`` (150 dpi) and ``NAME.svg``, with one style, the
Okabe-Ito colour-blind-safe palette (a fixed colour per method) and no date or version in the
file, so drawing the same run twice gives byte-identical files. Maps are drawn with y up and the
origin at the lower-left cell, as everywhere in gridnav.

One module per figure family:

- ``style``: the palette, each method's colour (:func:`method_color`) and the matplotlib style;
- ``canvas``: what every figure shares (a new figure, the map on an axis, saving PNG and SVG);
- ``paths``: the environment, the greedy paths and their visitation (Figures 1, 2 and 2b);
- ``training``: collisions, returns and the learners' diagnostics (Figures 3, 3b, 6 and 7);
- ``evaluation``: path smoothness, success and path length (Figures 4 and 5);
- ``render``: the figure names in report order, :class:`Renderer` and its second process.
"""

from __future__ import annotations

from gridnav.analysis.plots.evaluation import fig4_smoothness, fig5_success_length
from gridnav.analysis.plots.paths import (
    fig1_environment,
    fig2_paths,
    fig2b_visitation,
    most_common_path,
    visitation,
)
from gridnav.analysis.plots.render import (
    FIGURES,
    Renderer,
    close_worker,
    render_all,
    spawn_worker,
)
from gridnav.analysis.plots.style import (
    DPI,
    MARKER_COLOR,
    OBSTACLE_COLOR,
    OKABE_ITO,
    PLANNER_COLORS,
    STYLE,
    method_color,
)
from gridnav.analysis.plots.training import (
    fig3_collisions,
    fig3b_learning_curve,
    fig6_returns,
    fig7_training,
    read_training,
)

__all__ = [
    "FIGURES",
    "PLANNER_COLORS",
    "fig1_environment",
    "fig2_paths",
    "fig2b_visitation",
    "fig3_collisions",
    "fig3b_learning_curve",
    "fig4_smoothness",
    "fig5_success_length",
    "fig6_returns",
    "method_color",
    "most_common_path",
    "Renderer",
    "close_worker",
    "render_all",
    "spawn_worker",
    "visitation",
    # also public, named here so that they are re-exported
    "DPI",
    "MARKER_COLOR",
    "OBSTACLE_COLOR",
    "OKABE_ITO",
    "STYLE",
    "fig7_training",
    "read_training",
]
