"""Tests for gridnav.world.mapfiles: ASCII maps, ROS map_server maps (YAML + PGM), load_map."""

import os
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gridnav.world import mapfiles
from gridnav.world.mapfiles import (
    MAX_MAP_FILE_BYTES,
    bundled_maps,
    format_ascii,
    load_map,
    parse_ascii,
    parse_pgm,
    read_ascii,
    read_ros_map,
    write_ascii,
)
from gridnav.world.maps import GridMap, generate_map, paper_map

SMALL = """\
...G
.#..
S#..
"""

# --- ASCII -------------------------------------------------------------------------------------


def test_parse_ascii_top_line_is_highest_y():
    m = parse_ascii(SMALL)
    assert (m.width, m.height) == (4, 3)
    assert m.start == (0, 0) and m.goal == (3, 2)
    assert m.obstacles[0, 1] and m.obstacles[1, 1]  # (1, 0) and (1, 1)
    assert m.num_obstacles == 2
    assert m.name == "ascii"


def test_format_ascii_exact_text_and_round_trip():
    m = parse_ascii(SMALL, connectivity=8, name="small")
    assert format_ascii(m) == SMALL
    assert parse_ascii(format_ascii(m), connectivity=8) == m


def test_parse_ascii_tolerates_crlf_trailing_space_and_blank_edges():
    text = "\n\n...G  \r\n.#..\r\nS#..\r\n\n"
    assert parse_ascii(text) == parse_ascii(SMALL)


@pytest.mark.parametrize(
    "text, match",
    [
        ("", r"map: got an empty ASCII map"),
        ("\n  \n\n", r"map: got an empty ASCII map"),
        ("...G\n.#.\nS#..\n", r"map: line 2 has 3 characters, line 1 has 4; allowed only rect"),
        ("...G\n\nS#..\n", r"map: line 2 has 0 characters"),
        ("...G\n.x..\nS#..\n", r"map: unknown character 'x' at line 2, column 2; allowed '#'"),
        ("...G\n .#.\nS#..\n", r"unknown character ' ' at line 2, column 1"),
        ("...G\n.#..\n.#..\n", r"start: got 0 'S' cells, allowed exactly one"),
        ("..SG\n.#..\nS#..\n", r"start: got 2 'S' cells at \(0, 0\), \(2, 2\), allowed exactly"),
        ("....\n.#..\nS#..\n", r"goal: got 0 'G' cells, allowed exactly one"),
        ("...G\n.#.G\nS#..\n", r"goal: got 2 'G' cells"),
        ("SG\n", r"height: got 1, allowed an integer in \[2, 256\]"),
        ("S" + "." * 256 + "G\n" + "." * 258, r"map: got 258 columns, allowed 2 to 256"),
        ("S.\n" + "..\n" * 256 + ".G", r"map: got 258 rows, allowed 2 to 256"),
        ("S#\n#G\n", r"obstacles: no 4-connected path"),
        ("S.\nGG\n", r"goal: got 2 'G' cells"),
    ],
)
def test_parse_ascii_errors(text, match):
    with pytest.raises(ValueError, match=match):
        parse_ascii(text)


def test_parse_ascii_rejects_non_text():
    with pytest.raises(ValueError, match="map: got bytes, allowed ASCII map text"):
        parse_ascii(SMALL.encode())


def test_parse_ascii_diagonal_only_with_8():
    text = "#G\nS.\n"
    assert parse_ascii(text).optimal_length == 2
    assert parse_ascii(text, connectivity=8).optimal_length == 2  # no corner cutting
    assert parse_ascii(".G\nS.\n", connectivity=8).optimal_length == 1


@st.composite
def valid_maps(draw):
    w, h = draw(st.integers(2, 14)), draw(st.integers(2, 14))
    seed = draw(st.integers(0, 2**32))
    start = (draw(st.integers(0, w - 1)), draw(st.integers(0, h - 1)))
    goal = (draw(st.integers(0, w - 1)), draw(st.integers(0, h - 1)))
    if goal == start:
        goal = ((start[0] + 1) % w, start[1])
    connectivity = draw(st.sampled_from([4, 8]))
    return generate_map(
        seed, w, h, density=(0.0, 0.3), start=start, goal=goal, connectivity=connectivity
    )


@settings(derandomize=True, deadline=None, max_examples=80)
@given(valid_maps())
def test_every_valid_map_round_trips(m):
    text = format_ascii(m)
    assert parse_ascii(text, connectivity=m.connectivity) == m
    assert format_ascii(parse_ascii(text, connectivity=m.connectivity)) == text


@settings(
    derandomize=True, deadline=None, max_examples=300, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    st.one_of(
        st.text(),
        st.text(alphabet="#.SG\n\r \tx", max_size=80),
        st.lists(st.text(alphabet="#..SG", min_size=3, max_size=4), min_size=1, max_size=5).map(
            "\n".join
        ),
    )
)
def test_random_text_parses_or_raises_value_error(text):
    try:
        m = parse_ascii(text)
    except ValueError as err:
        assert str(err)  # a message, never empty
    else:
        assert isinstance(m, GridMap)
        assert parse_ascii(format_ascii(m)) == m


# --- ASCII files -------------------------------------------------------------------------------


def test_write_then_read_ascii(tmp_path):
    m = paper_map()
    path = tmp_path / "paper.txt"
    assert write_ascii(m, path) == path
    assert path.read_text() == format_ascii(m)
    back = read_ascii(path)
    assert back == m and back.name == "paper"
    assert read_ascii(str(path), connectivity=8).connectivity == 8
    assert os.listdir(tmp_path) == ["paper.txt"]  # no temporary file left behind


def test_write_ascii_replaces_existing_file_and_keeps_its_mode(tmp_path):
    path = tmp_path / "m.txt"
    path.write_text("old")
    os.chmod(path, 0o600)
    write_ascii(parse_ascii(SMALL), path)
    assert path.read_text() == SMALL
    assert (os.stat(path).st_mode & 0o777) == 0o600


def test_write_ascii_is_atomic_when_replace_fails(tmp_path, monkeypatch):
    path = tmp_path / "m.txt"
    path.write_text(SMALL)

    def broken_replace(src, dst):
        raise OSError("disk on fire")

    monkeypatch.setattr(mapfiles.os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk on fire"):
        write_ascii(paper_map(), path)
    assert path.read_text() == SMALL  # the old map is intact
    assert os.listdir(tmp_path) == ["m.txt"]  # and the temporary file is gone


def test_write_ascii_bad_targets(tmp_path):
    with pytest.raises(ValueError, match=r"folder .*missing.* does not exist"):
        write_ascii(paper_map(), tmp_path / "missing" / "m.txt")
    with pytest.raises(ValueError, match="is a directory"):
        write_ascii(paper_map(), tmp_path)
    with pytest.raises(ValueError, match="grid_map: got str, allowed a GridMap"):
        write_ascii("S.G", tmp_path / "m.txt")


def test_read_ascii_accepts_bom(tmp_path):
    path = tmp_path / "bom.txt"
    path.write_bytes(b"\xef\xbb\xbf" + SMALL.encode())
    assert read_ascii(path) == parse_ascii(SMALL)


def test_read_ascii_parse_errors_name_the_file(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("S.x\n..G\n")
    with pytest.raises(ValueError, match=r"bad\.txt: map: unknown character 'x' at line 1"):
        read_ascii(path)


@pytest.mark.parametrize("reader", [read_ascii, load_map])
def test_file_guards(tmp_path, reader):
    with pytest.raises(ValueError, match=r"nope\.txt: no such file"):
        reader(str(tmp_path / "nope.txt"))
    folder = tmp_path / "folder.txt"
    folder.mkdir()
    with pytest.raises(ValueError, match=r"folder\.txt: is a directory"):
        reader(str(folder))
    big = tmp_path / "big.txt"
    big.write_bytes(b"." * (MAX_MAP_FILE_BYTES + 1))
    with pytest.raises(ValueError, match=r"big\.txt: is larger than MAX_MAP_FILE_BYTES = 4194304"):
        reader(str(big))
    latin = tmp_path / "latin.txt"
    latin.write_bytes(b"S.\n\xe9G\n")
    with pytest.raises(ValueError, match=r"latin\.txt: is not UTF-8 text \(byte 0xe9 at offset 3"):
        reader(str(latin))
    binary = tmp_path / "binary.txt"
    binary.write_bytes(b"S.\x00\n.G\n")
    with pytest.raises(ValueError, match=r"binary\.txt: looks binary"):
        reader(str(binary))


def test_max_file_size_is_inclusive(tmp_path):
    path = tmp_path / "edge.txt"
    path.write_bytes(b"S.\n.G\n" + b"\n" * (MAX_MAP_FILE_BYTES - 6))
    assert read_ascii(path).goal == (1, 0)


def test_fifo_is_refused(tmp_path):
    fifo = tmp_path / "pipe.txt"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match=r"pipe\.txt: is not a regular file"):
        read_ascii(fifo)


# --- PGM ---------------------------------------------------------------------------------------


def pgm_p5(pixels, maxval=255, comment=True):
    """P5 bytes of u[H, W] pixels (top row first)."""
    pixels = np.asarray(pixels)
    h, w = pixels.shape
    header = b"P5\n" + (b"# written by a test\n" if comment else b"")
    header += f"{w} {h}\n{maxval}\n".encode()
    dtype = np.uint8 if maxval < 256 else np.dtype(">u2")
    return header + pixels.astype(dtype).tobytes()


def pgm_p2(pixels, maxval=255):
    pixels = np.asarray(pixels)
    h, w = pixels.shape
    rows = "\n".join(" ".join(str(int(v)) for v in row) for row in pixels)
    return f"P2\n# a plain PGM\n{w} # width\n{h}\n{maxval}\n{rows}\n".encode()


def test_parse_pgm_p5_and_p2_agree():
    pixels = np.array([[0, 10, 255], [128, 254, 1]])
    for data in (pgm_p5(pixels), pgm_p2(pixels)):
        got, maxval = parse_pgm(data)
        assert maxval == 255 and got.dtype == np.uint16
        assert np.array_equal(got, pixels)


def test_parse_pgm_16_bit_big_endian():
    pixels = np.array([[0, 65535], [256, 1]])
    data = pgm_p5(pixels, maxval=65535)
    assert data.endswith(b"\x00\x00\xff\xff\x01\x00\x00\x01")
    got, maxval = parse_pgm(data)
    assert maxval == 65535 and np.array_equal(got, pixels)
    got, _ = parse_pgm(pgm_p2(pixels, 65535))
    assert np.array_equal(got, pixels)


def test_parse_pgm_comment_between_every_header_field():
    data = b"P5#c0\n2#c1\n#c2\n1#c3\n255\n\x07\x08"
    got, maxval = parse_pgm(data)
    assert np.array_equal(got, [[7, 8]]) and maxval == 255


def test_parse_pgm_raster_byte_that_looks_like_whitespace():
    # The single whitespace after maxval ends the header; a first pixel of 10 ('\n') is data.
    got, _ = parse_pgm(b"P5 2 1 255\n\n\x20")
    assert np.array_equal(got, [[10, 32]])


@pytest.mark.parametrize(
    "data, match",
    [
        (b"", r"not a PGM image"),
        (b"\x89PNG\r\n\x1a\n", r"not a PGM image \(starts with b'\\x89P'\); allowed a PGM"),
        (b"P6\n2 2\n255\n" + bytes(12), r"not a PGM image"),
        (b"P5", r"truncated or malformed PGM header \(width missing"),
        (b"P5\n2 2 255", r"truncated or malformed PGM header \(no whitespace after maxval"),
        (b"P5\n2 2", r"\(maxval missing: the header ends\)"),
        (b"P5\n2 # c\n", r"height missing"),
        (b"P5\n2 x 255\n", r"height missing: the header has b'x' at byte 5"),
        (b"P5x2 2 255\n", r"malformed PGM header at byte 2"),
        (b"P5\n0 2\n255\n", r"PGM size 0x2; allowed at least 1x1"),
        (b"P5\n2 2\n0\n", r"PGM maxval 0; allowed 1 to 65535"),
        (b"P5\n2 2\n65536\n", r"PGM maxval 65536; allowed 1 to 65535"),
        (b"P5\n2 2\n255\n\x00\x00\x00", r"truncated PGM raster: 3 bytes for a 2x2 image"),
        (b"P5\n2 1\n300\n\x00\x00\x01", r"truncated PGM raster: 3 bytes .* allowed exactly 4"),
        (b"P5\n2 1\n15\n\x00\x10", r"PGM sample 16 at row 1, column 2 exceeds maxval 15"),
        (b"P2\n2 2\n255\n1 2 3", r"truncated PGM raster: 3 samples for a 2x2 image"),
        (b"P2\n2 1\n255\n1 2 3", r"extra PGM samples: 3 samples"),
        (b"P2\n2 1\n255\n1 -2", r"PGM sample b'-2' is not a number in \[0, 255\]"),
        (b"P2\n2 1\n255\n1 256", r"PGM sample 256 at row 1, column 2 exceeds maxval 255"),
        (b"P5\n257 2\n255\n", r"map is 257x2 pixels, bigger than 256x256"),
        (b"P5\n2 1000\n255\n", r"map is 2x1000 pixels, bigger than 256x256"),
        (b"P5\n1234567890 2\n255\n", r"PGM width has 10 digits; allowed at most 9"),
    ],
)
def test_parse_pgm_errors(data, match):
    with pytest.raises(ValueError, match=match):
        parse_pgm(data, source="img.pgm")


@settings(derandomize=True, deadline=None, max_examples=300)
@given(
    st.one_of(
        st.binary(max_size=64),
        st.builds(
            lambda magic, rest: magic + rest,
            st.sampled_from([b"P5", b"P2", b"P5\n", b"P2 3 2 255\n", b"P5 2 2 255\n"]),
            st.binary(max_size=40),
        ),
    )
)
def test_random_bytes_parse_or_raise_value_error(data):
    try:
        pixels, maxval = parse_pgm(data)
    except ValueError as err:
        assert str(err)
    else:
        assert pixels.ndim == 2 and pixels.max() <= maxval


# --- ROS map_server maps -----------------------------------------------------------------------

ROS_DEFAULTS = {
    "resolution": 0.05,
    "origin": "[-1.0, 2.5, 0.0]",
    "negate": 0,
    "occupied_thresh": 0.65,
    "free_thresh": 0.196,
}


def write_ros(folder, pixels, *, fmt="P5", image="map.pgm", maxval=255, yaml_name="map.yaml", **kw):
    """Write a map_server YAML and its PGM (at ``folder / image``) into ``folder``; returns the
    YAML path. ``keys`` override the YAML's fields (None drops one); values are YAML text."""
    image_path = folder / image
    image_path.parent.mkdir(parents=True, exist_ok=True)
    data = pgm_p5(pixels, maxval) if fmt == "P5" else pgm_p2(pixels, maxval)
    image_path.write_bytes(data)
    fields = {"image": image, **ROS_DEFAULTS, **kw}
    lines = [f"{k}: {v}" for k, v in fields.items() if v is not None]
    yaml_path = folder / yaml_name
    yaml_path.write_text("# a map_server map\n" + "\n".join(lines) + "\n")
    return yaml_path


# Image as drawn (top row first): 254 free (p = 0.0039), 0 occupied (p = 1), 205 unknown
# (p = 0.196..., not below free_thresh 0.196 and not above occupied_thresh).
IMAGE = np.array(
    [
        [0, 254, 254, 254],
        [254, 205, 0, 254],
        [254, 254, 254, 254],
    ]
)
# Expected obstacles, indexed [y, x] with row 0 = bottom = the image's last row.
EXPECTED = np.array(
    [
        [False, False, False, False],
        [False, True, True, False],
        [True, False, False, False],
    ]
)


@pytest.mark.parametrize("fmt", ["P5", "P2"])
def test_ros_map_exact_cells(tmp_path, fmt):
    m = read_ros_map(write_ros(tmp_path, IMAGE, fmt=fmt))
    assert np.array_equal(m.obstacles, EXPECTED)
    assert m.name == "map"
    assert m.start == (0, 0) and m.goal == (3, 2)  # nearest free cells to the corners


@pytest.mark.parametrize("fmt", ["P5", "P2"])
def test_ros_map_negate(tmp_path, fmt):
    # negate 1: p = v / 255, so the image above inverted gives the same map.
    m = read_ros_map(write_ros(tmp_path, 255 - IMAGE, fmt=fmt, negate=1))
    assert np.array_equal(m.obstacles, EXPECTED)
    # ...and the original image with negate 1 turns dark cells free, light cells occupied.
    image = np.array([[254, 0, 0], [0, 0, 0]])
    m = read_ros_map(write_ros(tmp_path, image, fmt=fmt, negate=1))
    assert np.array_equal(m.obstacles, [[False, False, False], [True, False, False]])


@pytest.mark.parametrize("fmt", ["P5", "P2"])
def test_ros_map_top_left_pixel_is_highest_y(tmp_path, fmt):
    w, h = 5, 4
    image = np.full((h, w), 254)
    image[0, 0] = 0  # the top-left pixel
    m = read_ros_map(write_ros(tmp_path, image, fmt=fmt))
    assert m.num_obstacles == 1
    assert not m.is_free(0, h - 1) and m.obstacles[h - 1, 0]
    assert m.start == (0, 0) and m.goal == (w - 1, h - 1)


def test_ros_map_thresholds_are_strict(tmp_path):
    # p = (255 - v) / 255: v = 153 gives p = 0.4 exactly; with free 0.4 it is not free.
    image = np.array([[153, 254, 254], [254, 254, 254]])
    m = read_ros_map(write_ros(tmp_path, image, free_thresh=0.4, occupied_thresh=0.9))
    assert m.obstacles[1, 0]
    m = read_ros_map(write_ros(tmp_path, image, free_thresh=0.41, occupied_thresh=0.9))
    assert not m.obstacles[1, 0]


def test_ros_map_unknown_is_obstacle_in_every_mode(tmp_path):
    image = np.array([[254, 128, 254], [254, 254, 254]])  # p = 0.498: unknown
    for mode in ("trinary", "scale"):
        m = read_ros_map(write_ros(tmp_path, image, mode=mode))
        assert m.obstacles[1, 1] and m.num_obstacles == 1


def test_ros_map_raw_mode(tmp_path):
    # raw: the pixel is the occupancy percentage; > 100 is unknown; negate is ignored.
    image = np.array([[0, 19, 20, 100], [101, 255, 0, 0], [0, 0, 0, 0]])
    expected = [[False] * 4, [True, True, False, False], [False, False, True, True]]
    for negate in (0, 1):
        m = read_ros_map(write_ros(tmp_path, image, mode="raw", negate=negate, free_thresh=0.2))
        assert np.array_equal(m.obstacles, expected)
        assert m.goal == (3, 1)


def test_ros_map_other_maxvals(tmp_path):
    # maxval 15: v = 14 is p = 1/15 (free), v = 0 occupied.
    image = np.array([[14, 0, 14], [14, 14, 14]])
    m = read_ros_map(write_ros(tmp_path, image, maxval=15))
    assert np.array_equal(m.obstacles, [[False, False, False], [False, True, False]])
    # maxval 65535: 30000 is p = 0.54, unknown.
    image16 = np.array([[65535, 0, 65535], [65535, 65535, 65535], [30000, 65535, 65535]])
    for fmt in ("P5", "P2"):
        m = read_ros_map(write_ros(tmp_path, image16, maxval=65535, fmt=fmt))
        expected = [[True, False, False], [False, False, False], [False, True, False]]
        assert np.array_equal(m.obstacles, expected)
        assert m.start == (1, 0)  # (1, 0) and (0, 1) tie: the corner's row wins


def test_ros_map_relative_image_in_subfolder_and_absolute(tmp_path, monkeypatch):
    yaml_path = write_ros(tmp_path, IMAGE, image="images/floor.pgm")
    monkeypatch.chdir("/")  # relative to the YAML, not to the working directory
    assert np.array_equal(read_ros_map(yaml_path).obstacles, EXPECTED)
    absolute = write_ros(tmp_path / "other", IMAGE, yaml_name="abs.yaml")
    text = absolute.read_text().replace("image: map.pgm", f"image: {tmp_path / 'other/map.pgm'}")
    moved = tmp_path / "abs.yaml"
    moved.write_text(text)
    assert np.array_equal(read_ros_map(moved).obstacles, EXPECTED)


def test_ros_map_explicit_start_goal_and_connectivity(tmp_path):
    m = read_ros_map(write_ros(tmp_path, IMAGE), start=(3, 0), goal=(1, 2), connectivity=8)
    assert (m.start, m.goal, m.connectivity) == ((3, 0), (1, 2), 8)


def test_ros_map_default_corners_skip_blocked_corners(tmp_path):
    image = np.full((4, 4), 254)
    image[3, 0] = image[3, 1] = image[2, 0] = 0  # lower-left corner and its neighbours
    image[0, 3] = 0  # upper-right corner
    m = read_ros_map(write_ros(tmp_path, image))
    assert m.start == (1, 1)  # distance sqrt(2) beats (2, 0) at distance 2
    assert m.goal == (2, 3)  # (2, 3) and (3, 2) tie at distance 1: the goal's row wins


def ros_error(tmp_path, match, image=IMAGE, **keys):
    yaml_path = write_ros(tmp_path, image, **keys)
    with pytest.raises(ValueError, match=match) as info:
        read_ros_map(yaml_path)
    assert str(yaml_path) in str(info.value)  # always names the YAML


@pytest.mark.parametrize(
    "keys, match",
    [
        ({"resolution": None}, r"missing key\(s\) resolution; a map_server YAML needs"),
        ({"negate": None, "free_thresh": None}, r"missing key\(s\) negate, free_thresh"),
        ({"resolution": 0}, r"resolution: got 0, allowed a number > 0"),
        ({"resolution": ".nan"}, r"resolution: got nan, allowed a number > 0"),
        ({"resolution": "fast"}, r"resolution: got 'fast', allowed a number > 0"),
        ({"origin": "[0, 0]"}, r"origin: got \[0, 0\], allowed \[x, y, yaw\]"),
        ({"negate": 2}, r"negate: got 2, allowed 0 or 1"),
        ({"negate": "'0'"}, r"negate: got '0', allowed 0 or 1"),
        ({"occupied_thresh": 1.5}, r"occupied_thresh: got 1.5, allowed a number in \[0, 1\]"),
        ({"free_thresh": -0.1}, r"free_thresh: got -0.1, allowed a number in \[0, 1\]"),
        ({"free_thresh": ".nan"}, r"free_thresh: got nan, allowed a number in \[0, 1\]"),
        ({"free_thresh": 0.65}, r"free_thresh: got 0.65, not below occupied_thresh 0.65"),
        ({"free_thresh": 0.7}, r"free_thresh: got 0.7, not below occupied_thresh"),
        ({"mode": "Trinary"}, r"mode: got 'Trinary', allowed one of trinary, scale, raw"),
        ({"image": "''"}, r"image: got '', allowed the path of a PGM image"),
        ({"image": "missing.pgm"}, r"image: .*missing\.pgm: no such file; allowed an existing PGM"),
    ],
)
def test_ros_map_bad_yaml_values(tmp_path, keys, match):
    yaml_path = write_ros(tmp_path, IMAGE)
    fields = {"image": "map.pgm", **ROS_DEFAULTS, **keys}
    yaml_path.write_text("".join(f"{k}: {v}\n" for k, v in fields.items() if v is not None))
    with pytest.raises(ValueError, match=match) as info:
        read_ros_map(yaml_path)
    assert str(yaml_path) in str(info.value)


def test_ros_map_bad_yaml_files(tmp_path):
    with pytest.raises(ValueError, match=r"gone\.yaml: no such file; allowed an existing ROS"):
        read_ros_map(tmp_path / "gone.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: [unclosed\nresolution: 0.05\n")
    with pytest.raises(ValueError, match=r"bad\.yaml: malformed YAML \("):
        read_ros_map(bad)
    bad.write_text("- just\n- a list\n")
    with pytest.raises(ValueError, match=r"bad\.yaml: YAML holds a list, allowed a mapping"):
        read_ros_map(bad)
    bad.write_text("")
    with pytest.raises(ValueError, match=r"bad\.yaml: YAML holds a NoneType"):
        read_ros_map(bad)


def test_ros_map_bad_images(tmp_path):
    yaml_path = write_ros(tmp_path, IMAGE)
    image = tmp_path / "map.pgm"
    image.write_bytes(pgm_p5(IMAGE)[:-3])
    with pytest.raises(ValueError, match=r"map\.yaml: image .*map\.pgm: truncated PGM raster"):
        read_ros_map(yaml_path)
    image.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(20))
    with pytest.raises(ValueError, match=r"map\.pgm: not a PGM image"):
        read_ros_map(yaml_path)
    image.unlink()
    image.mkdir()
    with pytest.raises(ValueError, match=r"map\.yaml: image: .*map\.pgm: is a directory"):
        read_ros_map(yaml_path)


def test_ros_map_too_big(tmp_path):
    ros_error(tmp_path, r"map is 257x2 pixels, bigger than 256x256", image=np.full((2, 257), 254))


def test_ros_map_without_free_space_or_path(tmp_path):
    ros_error(tmp_path, r"no free cell in the 3x2 image", image=np.zeros((2, 3)))
    ros_error(tmp_path, r"goal: got \(0, 0\), equal to start", image=np.array([[0, 0], [254, 0]]))
    wall = np.array([[254, 0, 254], [254, 0, 254]])
    ros_error(tmp_path, r"map\.yaml: obstacles: no 4-connected path", image=wall)
    ros_error(tmp_path, r"height: got 1", image=np.full((1, 5), 254))


def test_ros_map_explicit_start_on_obstacle(tmp_path):
    yaml_path = write_ros(tmp_path, IMAGE)
    with pytest.raises(ValueError, match=r"map\.yaml: start: got \(0, 2\), which is an obstacle"):
        read_ros_map(yaml_path, start=(0, 2))


# --- load_map ----------------------------------------------------------------------------------


def test_load_map_generated_specs():
    assert load_map("paper") == paper_map()
    assert load_map("paper", connectivity=8).connectivity == 8
    assert load_map("random:5") == generate_map(5)
    m = load_map("random:5:12x8")
    assert (m.width, m.height) == (12, 8)
    assert m == generate_map(5, 12, 8)
    assert m.name == "random-5-12x8"


@pytest.mark.parametrize(
    "spec, match",
    [
        ("random:", r"map: got 'random:', allowed 'random:SEED' or 'random:SEED:WxH'"),
        ("random:x", r"allowed 'random:SEED'"),
        ("random:-1", r"allowed 'random:SEED'"),
        ("random:1:10", r"allowed 'random:SEED'"),
        ("random:1:10x", r"allowed 'random:SEED'"),
        ("random:1:300x3", r"map 'random:1:300x3': width: got 300, allowed an integer in \[2, 256"),
        ("papr", r"map: unknown map 'papr' \(did you mean 'paper'\?\)"),
        ("randon:3", r"unknown map 'randon:3' \(did you mean 'random:SEED'\?\)"),
        ("mazee", r"unknown map 'mazee' \(did you mean 'maze'\?\)"),
        ("zzzzqqq", r"map: unknown map 'zzzzqqq'; allowed 'paper'"),
        ("", r"map: got an empty spec ''"),
        ("  ", r"map: got an empty spec"),
        ("no/such/map", r"no/such/map: no such file"),
        ("gone.yaml", r"gone\.yaml: no such file; allowed an existing ROS map YAML"),
        ("gone.txt", r"gone\.txt: no such file; allowed an existing ASCII map"),
        (42, r"map: got 42, allowed 'paper'"),
    ],
)
def test_load_map_bad_specs(spec, match):
    with pytest.raises(ValueError, match=match):
        load_map(spec)


def test_load_map_files(tmp_path):
    ascii_path = tmp_path / "small.txt"
    ascii_path.write_text(SMALL)
    assert load_map(str(ascii_path)) == parse_ascii(SMALL)
    assert load_map(ascii_path, connectivity=8).connectivity == 8  # PathLike too
    yaml_path = write_ros(tmp_path, IMAGE)
    assert np.array_equal(load_map(str(yaml_path)).obstacles, EXPECTED)
    yml = tmp_path / "copy.YML"
    yml.write_text(yaml_path.read_text())
    assert load_map(str(yml)).name == "copy"


def test_load_map_refuses_directories_and_unknown_file_types(tmp_path):
    with pytest.raises(ValueError, match=r"is a directory"):
        load_map(str(tmp_path))
    pgm = tmp_path / "map.pgm"
    pgm.write_bytes(pgm_p5(IMAGE))
    with pytest.raises(ValueError, match=r"map\.pgm: unknown map file type '\.pgm'.*give the YAML"):
        load_map(str(pgm))


def test_load_map_refuses_oversized_yaml(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_bytes(b"#" * (MAX_MAP_FILE_BYTES + 1))
    with pytest.raises(ValueError, match=r"big\.yaml: is larger than MAX_MAP_FILE_BYTES"):
        load_map(str(big))


@pytest.mark.parametrize(
    "name, size, length4, length8",
    [("maze", (11, 11), 20, 20), ("rooms", (13, 13), 24, 16), ("trap", (12, 12), 22, 17)],
)
def test_bundled_maps(name, size, length4, length8):
    assert name in bundled_maps()
    m = load_map(name)
    assert m.name == name and (m.width, m.height) == size
    assert m.start == (0, 0) and m.goal == (m.width - 1, m.height - 1)
    assert m.optimal_length == length4
    assert load_map(name, connectivity=8).optimal_length == length8


def test_bundled_names_do_not_shadow_specs():
    assert not {"paper", "random"} & set(bundled_maps())


# ------------------------------------------------------------------------------ family specs
def test_family_spec_builds_the_family_map():
    from gridnav.world.families import make_family

    m = load_map("family:rooms:20x20:2:rooms=3x3,extra=0.5")
    same = make_family("rooms", (20, 20), 2, rooms=(3, 3), extra=0.5)
    assert m == same
    assert load_map("family:trap:10x10:1", connectivity=8).connectivity == 8


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("family:maze:10x10", "allowed 'family:NAME:WxH:SEED'"),
        ("family:mase:10x10:1", "(did you mean 'maze'?)"),
        ("family:random:10x10:1:density", "parameter 'density' is not k=v"),
        ("family:random:10x10:1:density=0.9", "density: got 0.9, allowed"),
    ],
)
def test_bad_family_specs_name_the_problem(spec, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        load_map(spec)
