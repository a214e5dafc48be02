"""Map specs: :func:`load_map` turns a command-line map spec (``paper``, ``random:``,
``family:``, ``movingai:``, a bundled map's name, or a file read by its suffix or its header)
into a :class:`~gridnav.world.maps.GridMap`."""

from __future__ import annotations

import os
import re
from importlib import resources
from pathlib import Path

from gridnav.validation import suggest
from gridnav.world.mapfiles.ascii import parse_ascii, read_ascii
from gridnav.world.mapfiles.movingai import read_movingai
from gridnav.world.mapfiles.ros import read_ros_map
from gridnav.world.maps import GridMap, generate_map, paper_map

_RANDOM = re.compile(r"random:([0-9]{1,19})(?::([0-9]{1,4})x([0-9]{1,4}))?")
_SPEC_FORMS = (
    "'paper', 'random:SEED', 'random:SEED:WxH', 'family:NAME:WxH:SEED[:k=v,...]', a bundled "
    "map name, a .txt or .yaml path, a MovingAI .map path (read by its header), "
    "'movingai:PATH.map' or 'movingai:PATH.map#N'"
)
_FAMILY_SPEC = re.compile(r"family:([a-z]+):(\d+)x(\d+):(\d+)(?::(.+))?")
_FAMILY_FORM = (
    "allowed 'family:NAME:WxH:SEED' or 'family:NAME:WxH:SEED:k=v,...' (e.g. "
    "'family:maze:10x10:3' or 'family:random:20x20:1:density=0.3')"
)
_MOVINGAI_SPEC = "allowed 'movingai:PATH.map' or 'movingai:PATH.map#N' with N an integer >= 0"


def bundled_maps() -> tuple[str, ...]:
    """Names of the example maps in ``gridnav/world/maps_data`` (ASCII), for :func:`load_map`."""
    folder = resources.files("gridnav.world") / "maps_data"
    if not folder.is_dir():
        return ()
    return tuple(sorted(p.name[:-4] for p in folder.iterdir() if p.name.endswith(".txt")))


def _family_spec(spec: str, connectivity: int) -> GridMap:
    """The map of ``family:NAME:WxH:SEED[:k=v,...]`` (:func:`gridnav.world.families.make_family`;
    numbers in ``k=v`` are read as numbers, ``rooms=3x2`` as a pair)."""
    from gridnav.world.families import make_family

    match = _FAMILY_SPEC.fullmatch(spec)
    if not match:
        raise ValueError(f"map: got {spec!r}, {_FAMILY_FORM}")
    params = {}
    for item in (match[5] or "").split(","):
        if not item:
            continue
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"map: got {spec!r}: parameter {item!r} is not k=v; {_FAMILY_FORM}")
        params[key] = _spec_number(value)
    size = (int(match[2]), int(match[3]))
    try:
        return make_family(match[1], size, int(match[4]), connectivity=connectivity, **params)
    except (ValueError, TypeError) as err:
        raise ValueError(f"map {spec!r}: {err}") from None


def _spec_number(text: str):
    """``"0.3"`` -> 0.3, ``"2"`` -> 2, ``"3x2"`` -> (3, 2); anything else stays text."""
    if re.fullmatch(r"\d+x\d+", text):
        a, b = text.split("x")
        return (int(a), int(b))
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _random_map(spec: str, connectivity: int) -> GridMap:
    """The map of ``random:SEED`` or ``random:SEED:WxH``."""
    match = _RANDOM.fullmatch(spec)
    if not match:
        raise ValueError(
            f"map: got {spec!r}, allowed 'random:SEED' or 'random:SEED:WxH' with SEED an "
            "integer >= 0 and W, H integers (e.g. 'random:7' or 'random:7:20x15')"
        )
    seed = int(match[1])
    try:
        if match[2] is None:
            return generate_map(seed, connectivity=connectivity)
        width, height = int(match[2]), int(match[3])
        label = f"random-{seed}-{width}x{height}"
        return generate_map(seed, width, height, connectivity=connectivity, name=label)
    except ValueError as err:
        raise ValueError(f"map {spec!r}: {err}") from None


def _movingai_spec(spec: str, connectivity: int) -> GridMap:
    """The map of ``movingai:PATH.map`` or ``movingai:PATH.map#N``."""
    rest = spec[len("movingai:") :]
    head, hash_sign, tail = rest.rpartition("#")
    scenario = None
    if hash_sign and head.lower().endswith(".map"):
        if not (tail.isascii() and tail.isdecimal()) or len(tail) > 9:
            raise ValueError(f"map: got {spec!r}, {_MOVINGAI_SPEC}")
        rest, scenario = head, int(tail)
    if not rest.lower().endswith(".map") or len(rest) <= len(".map"):
        raise ValueError(f"map: got {spec!r}, {_MOVINGAI_SPEC}")
    return read_movingai(rest, scenario, connectivity)


_HEADER_FORMATS = (
    "allowed a MovingAI map (first line 'type octile'), an ASCII .txt ('#' obstacle, '.' free, "
    "'S' start, 'G' goal), a ROS map_server .yaml (give the YAML, not the image), or an "
    "explicit 'movingai:PATH.map[#N]'"
)


def _map_by_header(spec: str, connectivity: int) -> GridMap | None:
    """The map of a file whose name says nothing of its format, read by its first line:
    ``PATH`` or ``PATH#N`` (scenario N) whose file opens with ``type`` is a MovingAI map (as
    ``movingai:PATH[#N]``). None if no such file exists; a file with no known header is a
    ``ValueError`` listing the formats."""
    candidates = [(spec, None)]
    head, hash_sign, tail = spec.rpartition("#")
    if hash_sign and head and tail.isascii() and tail.isdecimal() and len(tail) <= 9:
        candidates.append((head, int(tail)))
    for name, scenario in candidates:
        path = Path(name)
        if not path.is_file():
            continue
        with open(path, "rb") as f:
            first = f.read(256).split(b"\n", 1)[0]
        first = first.decode("utf-8-sig", "replace").strip()
        if first.split(" ", 1)[0].lower() == "type":
            return read_movingai(path, scenario, connectivity)
        suffix = path.suffix.lower() or "(none)"
        raise ValueError(
            f"{path}: unknown map file type {suffix!r} and no known header (line 1 "
            f"{first[:40]!r}); {_HEADER_FORMATS}"
        )
    return None


def load_map(spec, connectivity: int | None = None) -> GridMap:
    """The map a spec names (the ``--map`` of the CLI), with ``connectivity`` moves:

    - ``"paper"``: :func:`~gridnav.world.maps.paper_map`;
    - ``"random:SEED"`` / ``"random:SEED:WxH"``: :func:`~gridnav.world.maps.generate_map` of that
      seed,
      10x10 or W wide and H high;
    - a bundled example's name (:func:`bundled_maps`);
    - a path to an ASCII ``.txt`` file (:func:`read_ascii`) or a ROS ``.yaml``
      (:func:`read_ros_map`, default start and goal);
    - a path to any other file (``PATH.map``, say) is read by its first line: a MovingAI
      header (``type octile``) makes it ``"movingai:PATH"``, and ``PATH#N`` picks scenario
      ``N`` as below; a file with no known header is refused with the formats listed;
    - ``"movingai:PATH.map"``: a MovingAI benchmark map (:func:`read_movingai`), start and goal
      from the first scenario line of the ``.scen`` beside it (``PATH.map.scen`` or
      ``PATH.scen``), else the free cells nearest the lower-left and upper-right corners;
      ``"movingai:PATH.map#N"``: start and goal from scenario line ``N`` (0-based among the
      scenario lines).

    ``connectivity`` None (the default) means each format's own: 8 (octile, the benchmark's
    moves) for MovingAI maps (``movingai:`` or found by header), 4 for everything else. An
    explicit 4 or 8 is used for every spec, MovingAI maps included (4 keeps every goal
    reachable: see :func:`read_movingai`). Callers that always pass a number (the CLI's
    ``--connectivity`` defaults to 4) therefore get 4-connected MovingAI maps unless they ask
    for 8.

    Names win over files of the same name. Files are refused when missing, directories, larger
    than ``MAX_MAP_FILE_BYTES`` or (ASCII) not UTF-8 text; an unknown name gets the nearest
    known one suggested. Every problem is a ``ValueError``.
    """
    if isinstance(spec, os.PathLike):
        spec = os.fspath(spec)
    if not isinstance(spec, str):
        raise ValueError(f"map: got {spec!r}, allowed {_SPEC_FORMS}")
    if not spec.strip():
        raise ValueError(f"map: got an empty spec {spec!r}, allowed {_SPEC_FORMS}")
    if spec.startswith("movingai:"):
        return _movingai_spec(spec, 8 if connectivity is None else connectivity)
    if spec.startswith("family:"):
        return _family_spec(spec, 4 if connectivity is None else connectivity)
    given, connectivity = connectivity, 4 if connectivity is None else connectivity
    if spec == "paper":
        return paper_map(connectivity)
    if spec.startswith("random:"):
        return _random_map(spec, connectivity)
    names = bundled_maps()
    if spec in names:
        text = (resources.files("gridnav.world") / "maps_data" / f"{spec}.txt").read_text("utf-8")
        return parse_ascii(text, connectivity, name=spec)
    path = Path(spec)
    suffix = path.suffix.lower()
    if suffix == ".txt":
        return read_ascii(path, connectivity)
    if suffix in (".yaml", ".yml"):
        return read_ros_map(path, connectivity=connectivity)
    try:
        is_dir = path.is_dir()
    except OSError as e:  # a name the OS refuses (too long, say): no such file can exist
        raise ValueError(f"{path}: cannot read ({e.strerror}); allowed {_SPEC_FORMS}") from None
    if is_dir:
        raise ValueError(f"{path}: is a directory; allowed {_SPEC_FORMS}")
    by_header = _map_by_header(spec, 8 if given is None else given)
    if by_header is not None:
        return by_header
    if os.sep in spec or (os.altsep and os.altsep in spec) or suffix:
        raise ValueError(f"{path}: no such file; allowed {_SPEC_FORMS}")
    known = ("paper", "random", "movingai", *names)
    shown = {"random": "random:SEED", "movingai": "movingai:PATH.map"}
    hint = suggest(spec.split(":")[0], known, cutoff=0.5, show=lambda n: shown.get(n, n))
    raise ValueError(f"map: unknown map {spec!r}{hint}; allowed {_SPEC_FORMS}")
