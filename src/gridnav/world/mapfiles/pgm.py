"""PGM (Netpbm grayscale) images, the pixels of a ROS map: P5 binary and P2 plain, maxval
1..65535."""

from __future__ import annotations

import re

import numpy as np

from gridnav.world.maps import MAX_SIZE

_PGM_SPACE = b" \t\n\r\x0b\x0c"
_PGM_DIGITS = b"0123456789"


def _pgm_header(data: bytes, source: str) -> tuple[bytes, int, int, int, int]:
    """(magic, width, height, maxval, offset of the first raster byte)."""
    magic = data[:2]
    if magic not in (b"P5", b"P2"):
        raise ValueError(
            f"{source}: not a PGM image (starts with {data[:2]!r}); allowed a PGM, binary 'P5' "
            "or plain 'P2' (convert PNG and others to PGM first)"
        )
    pos, fields, n = 2, [], len(data)
    for label in ("width", "height", "maxval"):
        if pos < n and data[pos] not in _PGM_SPACE and data[pos] != ord("#"):
            raise ValueError(f"{source}: malformed PGM header at byte {pos}; allowed whitespace")
        while pos < n and (data[pos] in _PGM_SPACE or data[pos] == ord("#")):
            if data[pos] == ord("#"):  # a comment runs to the end of its line
                while pos < n and data[pos] not in b"\r\n":
                    pos += 1
            else:
                pos += 1
        begin = pos
        while pos < n and data[pos] in _PGM_DIGITS:
            pos += 1
        if pos == begin:
            what = "ends" if pos >= n else f"has {data[pos : pos + 1]!r} at byte {pos}"
            raise ValueError(
                f"{source}: truncated or malformed PGM header ({label} missing: the header "
                f"{what}); allowed a decimal {label}"
            )
        if pos - begin > 9:
            raise ValueError(f"{source}: PGM {label} has {pos - begin} digits; allowed at most 9")
        fields.append(int(data[begin:pos]))
    width, height, maxval = fields
    if pos >= n or data[pos] not in _PGM_SPACE:
        raise ValueError(
            f"{source}: truncated or malformed PGM header (no whitespace after maxval at byte "
            f"{pos}); allowed one whitespace character before the pixels"
        )
    if width < 1 or height < 1:
        raise ValueError(f"{source}: PGM size {width}x{height}; allowed at least 1x1")
    if width > MAX_SIZE or height > MAX_SIZE:
        raise ValueError(
            f"{source}: map is {width}x{height} pixels, bigger than {MAX_SIZE}x{MAX_SIZE}; "
            f"allowed at most {MAX_SIZE} pixels on each side"
        )
    if not 1 <= maxval <= 65535:
        raise ValueError(f"{source}: PGM maxval {maxval}; allowed 1 to 65535")
    return magic, width, height, maxval, pos + 1


def parse_pgm(data: bytes, source: str = "PGM") -> tuple[np.ndarray, int]:
    """``(pixels, maxval)`` of a PGM image: ``pixels`` is ``u16[H, W]`` as stored, top row first;
    ``maxval`` the header's white value. P5 (binary; 2 bytes big-endian per pixel when maxval
    > 255) and P2 (plain decimal), ``#`` comments in the header (and in a P2 raster). A P5 file
    may hold more after the first image (Netpbm allows several); only the first is read. Any
    problem is a ``ValueError`` naming ``source``; sides over ``MAX_SIZE`` are refused."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise ValueError(f"{source}: got {type(data).__name__}, allowed PGM bytes")
    data = bytes(data)
    magic, width, height, maxval, pos = _pgm_header(data, source)
    count = width * height
    if magic == b"P5":
        itemsize = 1 if maxval < 256 else 2
        need = count * itemsize
        if len(data) - pos < need:
            raise ValueError(
                f"{source}: truncated PGM raster: {len(data) - pos} bytes for a {width}x{height} "
                f"image, allowed exactly {need}"
            )
        dtype = np.uint8 if itemsize == 1 else np.dtype(">u2")
        pixels = np.frombuffer(data, dtype=dtype, count=count, offset=pos).astype(np.uint16)
    else:
        body = re.sub(rb"#[^\r\n]*", b" ", data[pos:])
        tokens = body.split()
        if len(tokens) != count:
            problem = "truncated PGM raster" if len(tokens) < count else "extra PGM samples"
            raise ValueError(
                f"{source}: {problem}: {len(tokens)} samples for a {width}x{height} image, "
                f"allowed exactly {count}"
            )
        for tok in tokens:
            if len(tok) > 5 or not tok.isdigit():
                raise ValueError(
                    f"{source}: PGM sample {tok[:12]!r} is not a number in [0, {maxval}]"
                )
        pixels = np.array([int(tok) for tok in tokens], dtype=np.int64)
    if pixels.max() > maxval:
        bad = int(np.argmax(pixels > maxval))
        raise ValueError(
            f"{source}: PGM sample {int(pixels[bad])} at row {bad // width + 1}, column "
            f"{bad % width + 1} exceeds maxval {maxval}; allowed 0 to {maxval}"
        )
    return pixels.astype(np.uint16).reshape(height, width), maxval
