"""Binary format of a run's trace chunks (and of stored profile curves).

A chunk holds equal-length channels, each a little-endian float32 or float64 array; one
database row per chunk, not per sample. Layout of format version 1 (all integers
little-endian)::

    offset  size  field
    0       4     magic b"VRTC"
    4       2     format version (1)
    6       2     number of channels C
    8       4     number of samples N (per channel)
    12      ...   C channel descriptors: u8 name length L, L bytes UTF-8 name,
                  u8 dtype code (b"f" float32, b"d" float64)
    ...     ...   C arrays in descriptor order, N * itemsize bytes each
    end-4   4     CRC-32 of every byte before it

The version is checked on decode, so a later format can be added beside this one and old
rows stay readable.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

MAGIC = b"VRTC"
FORMAT_VERSION = 1
MAX_CHANNELS = 255
MAX_NAME_BYTES = 255
_HEADER = struct.Struct("<4sHHI")
_DTYPES = {b"f": np.dtype("<f4"), b"d": np.dtype("<f8")}
_CODES = {np.dtype("<f4"): b"f", np.dtype("<f8"): b"d"}


class TraceFormatError(ValueError):
    """A blob is not a valid trace chunk (bad magic, version, length or checksum)."""


@dataclass(frozen=True)
class TraceChunk:
    channels: dict[str, np.ndarray]
    format_version: int = FORMAT_VERSION

    @property
    def n_samples(self) -> int:
        return len(next(iter(self.channels.values()))) if self.channels else 0


def encode(channels: Mapping[str, object], *, dtypes: Mapping[str, str] | None = None) -> bytes:
    """Encode equal-length channels. A channel keeps its dtype when it is float32 or float64
    (else becomes float64) unless ``dtypes`` names ``"float32"``/``"float64"`` for it."""
    if len(channels) > MAX_CHANNELS:
        raise ValueError(f"at most {MAX_CHANNELS} channels, got {len(channels)}")
    dtypes = dtypes or {}
    arrays: list[tuple[bytes, np.ndarray]] = []
    n: int | None = None
    for name, values in channels.items():
        raw = name.encode("utf-8")
        if not raw or len(raw) > MAX_NAME_BYTES:
            raise ValueError(f"channel name {name!r} must have 1 to {MAX_NAME_BYTES} bytes")
        a = np.asarray(values)
        if a.ndim != 1:
            raise ValueError(f"channel {name!r} must be one-dimensional, got shape {a.shape}")
        want = dtypes.get(name)
        if want is not None:
            dt = np.dtype(want).newbyteorder("<")
        elif a.dtype in (np.float32, np.float64):
            dt = a.dtype.newbyteorder("<")
        else:
            dt = np.dtype("<f8")
        if dt not in _CODES:
            raise ValueError(f"channel {name!r}: dtype must be float32 or float64, got {want}")
        if n is None:
            n = len(a)
        elif len(a) != n:
            raise ValueError(f"channel {name!r} has {len(a)} samples, the first has {n}")
        arrays.append((raw, a.astype(dt, copy=False)))
    parts = [_HEADER.pack(MAGIC, FORMAT_VERSION, len(arrays), n or 0)]
    for raw, a in arrays:
        parts.append(bytes([len(raw)]) + raw + _CODES[a.dtype])
    parts.extend(a.tobytes() for _, a in arrays)
    body = b"".join(parts)
    return body + struct.pack("<I", zlib.crc32(body))


def decode(blob: bytes) -> TraceChunk:
    """Decode a chunk; the arrays are read-only views copied out of ``blob``."""
    blob = bytes(blob)
    if len(blob) < _HEADER.size + 4:
        raise TraceFormatError(f"a chunk needs at least {_HEADER.size + 4} bytes, got {len(blob)}")
    magic, version, n_ch, n = _HEADER.unpack_from(blob, 0)
    if magic != MAGIC:
        raise TraceFormatError(f"bad magic {magic!r}, expected {MAGIC!r}")
    if version != FORMAT_VERSION:
        raise TraceFormatError(f"unsupported trace format version {version}")
    (crc,) = struct.unpack_from("<I", blob, len(blob) - 4)
    if zlib.crc32(blob[:-4]) != crc:
        raise TraceFormatError("checksum mismatch: the chunk is corrupt")
    pos = _HEADER.size
    descs: list[tuple[str, np.dtype]] = []
    try:
        for _ in range(n_ch):
            length = blob[pos]
            name = blob[pos + 1 : pos + 1 + length].decode("utf-8")
            code = blob[pos + 1 + length : pos + 2 + length]
            if code not in _DTYPES:
                raise TraceFormatError(f"channel {name!r}: unknown dtype code {code!r}")
            descs.append((name, _DTYPES[code]))
            pos += 2 + length
    except (IndexError, UnicodeDecodeError) as err:
        raise TraceFormatError("truncated or invalid channel table") from err
    expected = pos + sum(n * dt.itemsize for _, dt in descs) + 4
    if expected != len(blob):
        raise TraceFormatError(f"length mismatch: expected {expected} bytes, got {len(blob)}")
    channels: dict[str, np.ndarray] = {}
    for name, dt in descs:
        a = np.frombuffer(blob, dtype=dt, count=n, offset=pos)
        channels[name] = a
        pos += n * dt.itemsize
    return TraceChunk(channels=channels, format_version=version)


def concat(chunks: list[TraceChunk]) -> dict[str, np.ndarray]:
    """Join chunks (in order) channel by channel; channels missing in some chunk are refused."""
    if not chunks:
        return {}
    names = list(chunks[0].channels)
    for i, c in enumerate(chunks[1:], start=1):
        if list(c.channels) != names:
            raise TraceFormatError(f"chunk {i} has channels {list(c.channels)}, not {names}")
    return {k: np.concatenate([c.channels[k] for c in chunks]) for k in names}
