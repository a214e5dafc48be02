"""Map files: the ASCII format (read and write), ROS ``map_server`` maps (YAML + PGM), MovingAI
benchmark maps and scenarios (``.map`` + ``.scen``), and :func:`load_map`, which turns a
command-line map spec into a :class:`~gridnav.world.maps.GridMap`.

ASCII: one text line per row, ``#`` obstacle, ``.`` free, ``S`` start, ``G`` goal; the top text
line is the highest y (as the map is drawn), so line ``i`` of ``H`` holds ``y = H - 1 - i``.

ROS: the YAML of ``map_server`` (``image``, ``resolution``, ``origin``, ``negate``,
``occupied_thresh``, ``free_thresh``, optional ``mode``) and the PGM image it names; the image's
top row is the map's highest y. See :func:`read_ros_map` for how pixels become obstacles.

MovingAI (Sturtevant 2012): a ``.map`` is a short header and rows of symbols, the first row the
top of the map; a ``.scen`` lists start/goal pairs counted from the top-left with their optimal
octile lengths. See :func:`parse_movingai_map`, :func:`parse_movingai_scen` and
:func:`read_movingai`.

Every file is checked before it is parsed (see :func:`read_bytes`); every problem is a
``ValueError`` that names the file.

One module per format, every name re-exported here: ``ascii`` (ASCII maps), ``pgm`` (PGM
images), ``ros`` (ROS map_server YAML), ``movingai`` (``.map``, ``.scen``), ``load``
(:func:`load_map`, its specs and the bundled maps) and ``_common`` (the file checks every reader
shares). A new format is a module here, a spec in ``load`` and its names in ``__all__``.
"""

from __future__ import annotations

import os  # noqa: F401  (kept as an attribute: callers and tests patch mapfiles.os)

from gridnav.validation import suggest  # noqa: F401  (re-exported, as before the split)
from gridnav.world.mapfiles._common import MAX_MAP_FILE_BYTES, read_bytes, read_text
from gridnav.world.mapfiles.ascii import (
    ASCII_CHARS,
    format_ascii,
    parse_ascii,
    read_ascii,
    write_ascii,
)
from gridnav.world.mapfiles.load import bundled_maps, load_map
from gridnav.world.mapfiles.movingai import (
    MOVINGAI_BLOCKED,
    MOVINGAI_PASSABLE,
    SCEN_FIELDS,
    MovingAIScenario,
    format_movingai_map,
    movingai_scen_path,
    parse_movingai_map,
    parse_movingai_scen,
    read_movingai,
    read_movingai_map,
    read_movingai_scen,
)
from gridnav.world.mapfiles.pgm import parse_pgm
from gridnav.world.mapfiles.ros import ROS_MODES, ROS_REQUIRED_KEYS, read_ros_map
from gridnav.world.maps import (  # noqa: F401  (re-exported, as before the split)
    MAX_SIZE,
    MIN_SIZE,
    GridMap,
    generate_map,
    paper_map,
)

__all__ = [
    "ASCII_CHARS",
    "MAX_MAP_FILE_BYTES",
    "MOVINGAI_BLOCKED",
    "MOVINGAI_PASSABLE",
    "ROS_MODES",
    "ROS_REQUIRED_KEYS",
    "SCEN_FIELDS",
    "MovingAIScenario",
    "bundled_maps",
    "format_ascii",
    "format_movingai_map",
    "load_map",
    "movingai_scen_path",
    "parse_ascii",
    "parse_movingai_map",
    "parse_movingai_scen",
    "parse_pgm",
    "read_ascii",
    "read_bytes",
    "read_movingai",
    "read_movingai_map",
    "read_movingai_scen",
    "read_ros_map",
    "read_text",
    "write_ascii",
]
