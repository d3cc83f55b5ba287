"""The few pieces of the protobuf wire format that wpsim's hot paths need, written by hand.

- Encoding: varints, tags and length-delimited fields (:func:`field_varint`, :func:`field_double`,
  :func:`field_bytes`, :func:`field_string`, :func:`field_packed`, …). Packed repeated
  ``double`` / ``fixed32`` fields are a tag, a varint length and the array's little-endian bytes,
  so a numpy array is encoded with no per-value Python work.
- Decoding: :func:`iter_fields` walks the fields of one message (for the small messages), and
  :func:`decode` turns a message into a dict by a :class:`MessageType`.
- Message types: :func:`message_types` reads the fields of each message from a compiled
  ``google.protobuf.FileDescriptorSet`` (protoc's output, the schema data of MCAP's ``protobuf``
  encoding), with the protobuf package's own descriptor classes.

Why by hand: the protobuf package's generated classes copy every packed value into a Python
list (measured on a 36 000-row trace block, ``bench/bench_logging.py``'s codec comparison);
writing a column's bytes directly and reading it back with :func:`numpy.frombuffer` costs one
copy per column.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Iterator
from dataclasses import dataclass

import numba
import numpy as np

WIRE_VARINT = 0
WIRE_I64 = 1
WIRE_LEN = 2
WIRE_I32 = 5

_D = struct.Struct("<d")
_F32 = struct.Struct("<I")


class ProtobufError(ValueError):
    """A message that does not follow the protobuf wire format."""


# --------------------------------------------------------------------------- encoding


_SMALL = [bytes((i,)) for i in range(128)]


def varint(value: int) -> bytes:
    """The base-128 varint of a non-negative integer (negative int64 as two's complement)."""
    if 0 <= value < 128:
        return _SMALL[value]
    if value < 0:
        value += 1 << 64
    out = bytearray()
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


@functools.cache
def tag(number: int, wire: int) -> bytes:
    return varint((number << 3) | wire)


def field_varint(number: int, value: int) -> bytes:
    """An int32/int64/uint32/uint64/bool/enum field."""
    return tag(number, WIRE_VARINT) + varint(int(value))


def field_double(number: int, value: float) -> bytes:
    return tag(number, WIRE_I64) + _D.pack(value)


def field_bytes(number: int, data: bytes) -> bytes:
    return tag(number, WIRE_LEN) + varint(len(data)) + data


def field_string(number: int, text: str) -> bytes:
    return field_bytes(number, text.encode())


def field_packed(number: int, array: np.ndarray) -> bytes:
    """A packed repeated ``double`` (float64) or ``fixed32`` (uint32) field from an array."""
    data = np.ascontiguousarray(array).astype(array.dtype.newbyteorder("<"), copy=False)
    return tag(number, WIRE_LEN) + varint(data.nbytes) + data.tobytes()


# --------------------------------------------------------------------------- decoding


def read_varint(buf: bytes | memoryview, pos: int) -> tuple[int, int]:
    """(value, next position) of the varint at ``pos``."""
    try:
        b = buf[pos]
    except IndexError:
        raise ProtobufError("truncated varint") from None
    if b < 0x80:
        return b, pos + 1
    result = 0
    shift = 0
    while True:
        try:
            b = buf[pos]
        except IndexError:
            raise ProtobufError("truncated varint") from None
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise ProtobufError("varint longer than 10 bytes")


def iter_fields(
    buf: bytes | memoryview, start: int = 0, end: int | None = None
) -> Iterator[tuple[int, int, int, int]]:
    """Yield ``(field number, wire type, value, position)`` for each field of a message.

    For varint fields ``value`` is the integer; for fixed64/fixed32 and length-delimited fields
    it is the length in bytes and ``position`` the offset where the payload starts.
    """
    end = len(buf) if end is None else end
    pos = start
    while pos < end:
        key, pos = read_varint(buf, pos)
        number, wire = key >> 3, key & 7
        if wire == WIRE_VARINT:
            value, pos = read_varint(buf, pos)
            yield number, wire, value, pos
            continue
        if wire == WIRE_I64:
            length = 8
        elif wire == WIRE_I32:
            length = 4
        elif wire == WIRE_LEN:
            length, pos = read_varint(buf, pos)
        else:
            raise ProtobufError(f"unsupported wire type {wire} (field {number})")
        if pos + length > end:
            raise ProtobufError(f"field {number} runs past the end of the message")
        yield number, wire, length, pos
        pos += length


# --------------------------------------------------------------------------- message types

#: Scalar types: name -> wire type of a singular field.
SCALARS: dict[str, int] = {
    "double": WIRE_I64,
    "float": WIRE_I32,
    "int64": WIRE_VARINT,
    "uint64": WIRE_VARINT,
    "int32": WIRE_VARINT,
    "fixed64": WIRE_I64,
    "fixed32": WIRE_I32,
    "bool": WIRE_VARINT,
    "string": WIRE_LEN,
    "bytes": WIRE_LEN,
    "uint32": WIRE_VARINT,
    "sfixed32": WIRE_I32,
    "sfixed64": WIRE_I64,
}
#: google.protobuf.FieldDescriptorProto.Type -> scalar name (11 message, 14 enum: not scalars).
_TYPE_NAMES: dict[int, str] = {
    1: "double",
    2: "float",
    3: "int64",
    4: "uint64",
    5: "int32",
    6: "fixed64",
    7: "fixed32",
    8: "bool",
    9: "string",
    12: "bytes",
    13: "uint32",
    15: "sfixed32",
    16: "sfixed64",
}


@dataclass(frozen=True, slots=True)
class Field:
    name: str
    number: int
    type: str  # a scalar name, or a fully-qualified message / enum name with a leading dot
    repeated: bool


@dataclass(frozen=True, slots=True)
class MessageType:
    """A message's fields as the hand-written codec needs them; ``full_name`` is
    ``package.Name``. Built from a compiled descriptor by :func:`message_types`."""

    full_name: str
    fields: tuple[Field, ...]

    @property
    def name(self) -> str:
        return self.full_name.rsplit(".", 1)[-1]

    def field(self, name: str) -> Field:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"{self.full_name} has no field {name!r}")


def message_types(descriptor_set: bytes) -> dict[str, MessageType]:
    """The top-level messages of a binary ``google.protobuf.FileDescriptorSet`` (as protoc
    writes it), by full name, read with the protobuf package's descriptor classes."""
    from google.protobuf import descriptor_pb2

    fds = descriptor_pb2.FileDescriptorSet.FromString(descriptor_set)
    out: dict[str, MessageType] = {}
    for file in fds.file:
        prefix = f"{file.package}." if file.package else ""
        for msg in file.message_type:
            fields = tuple(
                Field(
                    f.name,
                    f.number,
                    _TYPE_NAMES.get(f.type, f.type_name),
                    f.label == descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED,
                )
                for f in msg.field
            )
            out[prefix + msg.name] = MessageType(prefix + msg.name, fields)
    return out


# --------------------------------------------------------------------------- small messages

_FIXED = {"double": "<f8", "fixed64": "<u8", "fixed32": "<u4", "sfixed64": "<i8", "bool": "u1"}
_NUMPY = {"double": np.dtype("<f8"), "fixed32": np.dtype("<u4"), "fixed64": np.dtype("<u8")}
_PACK = {"double": struct.Struct("<d"), "fixed64": struct.Struct("<Q"), "fixed32": _F32}


@functools.cache
def _plan(msg: MessageType) -> tuple[tuple[str, str, bool, bytes], ...]:
    """(name, type, repeated, tag bytes) of each field, for the encoder."""
    out = []
    for f in msg.fields:
        if f.type not in SCALARS:
            raise TypeError(f"{msg.full_name}.{f.name}: nested messages are not supported here")
        wire = WIRE_LEN if f.repeated and f.type != "string" else SCALARS[f.type]
        out.append((f.name, f.type, f.repeated, tag(f.number, wire)))
    return tuple(out)


def encode(msg: MessageType, values: dict[str, object]) -> bytes:
    """Encode a flat message (scalars, strings, packed/repeated scalars) from a dict.

    Every field of ``msg`` must be in ``values`` (a missing one is an error, not a default);
    scalars are written even when zero, so the layout does not depend on the values.
    """
    out = bytearray()
    for name, kind, repeated, key in _plan(msg):
        try:
            value = values[name]
        except KeyError:
            raise KeyError(f"{msg.full_name}: no value for field {name!r}") from None
        if repeated:
            if kind == "string":
                for text in value:  # type: ignore[union-attr]
                    data = str(text).encode()
                    out += key + varint(len(data)) + data
            elif kind in _NUMPY:
                arr = np.ascontiguousarray(value, dtype=_NUMPY[kind])
                out += key + varint(arr.nbytes) + arr.tobytes()
            else:
                raise TypeError(f"{msg.full_name}.{name}: unsupported repeated {kind}")
        elif kind in _PACK:
            out += key + _PACK[kind].pack(value)
        elif kind == "string":
            data = str(value).encode()
            out += key + varint(len(data)) + data
        elif kind in ("uint32", "uint64", "int32", "int64", "bool"):
            out += key + varint(int(value))  # type: ignore[call-overload]
        else:
            raise TypeError(f"{msg.full_name}.{name}: unsupported type {kind}")
    return bytes(out)


def _default(fld: Field) -> object:
    if fld.repeated:
        return [] if fld.type == "string" else np.empty(0, _NUMPY[fld.type])
    return {"double": 0.0, "string": "", "bool": False}.get(fld.type, 0)


@functools.cache
def _by_number(msg: MessageType) -> dict[int, Field]:
    return {f.number: f for f in msg.fields}


def decode(msg: MessageType, buf: bytes | memoryview) -> dict[str, object]:
    """Decode a flat message encoded by :func:`encode` (or by any protobuf encoder).

    Missing fields take proto3 defaults; unknown fields are skipped; packed and unpacked repeated
    scalars are both accepted.
    """
    by_number = _by_number(msg)
    out: dict[str, object] = {}
    repeated: dict[str, list] = {}
    for number, wire, value, pos in iter_fields(buf):
        fld = by_number.get(number)
        if fld is None:
            continue
        kind = fld.type
        expected = SCALARS.get(kind, WIRE_LEN)
        if wire != expected and not (fld.repeated and wire == WIRE_LEN):
            raise ProtobufError(
                f"{msg.full_name}.{fld.name}: wire type {wire}, expected {expected}"
            )
        if kind == "string":
            text = bytes(buf[pos : pos + value]).decode()
            if fld.repeated:
                repeated.setdefault(fld.name, []).append(text)
            else:
                out[fld.name] = text
        elif kind == "bytes":
            out[fld.name] = bytes(buf[pos : pos + value])
        elif kind in _NUMPY:
            dtype = _NUMPY[kind]
            count = value // dtype.itemsize if wire == WIRE_LEN else 1
            arr = np.frombuffer(buf, dtype, count, pos)
            if fld.repeated:
                repeated.setdefault(fld.name, []).append(arr)
            else:
                out[fld.name] = arr[0].item()
        elif kind == "bool":
            out[fld.name] = bool(value)
        elif kind == "int64" and value >= 1 << 63:
            out[fld.name] = value - (1 << 64)
        else:
            out[fld.name] = value
    for name, parts in repeated.items():
        if parts and isinstance(parts[0], np.ndarray):
            out[name] = np.concatenate(parts) if len(parts) > 1 else parts[0].copy()
        else:
            out[name] = parts
    for fld in msg.fields:
        if fld.name not in out:
            out[fld.name] = _default(fld)
    return out


# --------------------------------------------------------------------------- fixed layouts


@functools.cache
def _tags(msg: MessageType) -> dict[str, bytes]:
    """The key bytes of each field of a fixed-layout message."""
    return {
        f.name: tag(f.number, WIRE_VARINT if f.type == "bool" else SCALARS[f.type])
        for f in msg.fields
    }


@functools.cache
def fixed_layout(msg: MessageType) -> np.dtype:
    """The packed structured dtype of ``msg`` encoded with every field present, in field order,
    for a message made only of singular fixed-size fields (double, fixed32/64, bool):
    ``tag_<name>`` (its key bytes) then ``<name>``, for each field."""
    parts: list[tuple] = []
    for f in msg.fields:
        if f.repeated or f.type not in _FIXED:
            raise TypeError(f"{msg.full_name}.{f.name} has no fixed-size encoding")
        n = len(_tags(msg)[f.name])
        parts += [(f"tag_{f.name}", "u1", (n,)) if n > 1 else (f"tag_{f.name}", "u1")]
        parts.append((f.name, _FIXED[f.type]))
    return np.dtype(parts)


def encode_fixed(msg: MessageType, columns: dict[str, np.ndarray]) -> np.ndarray:
    """(N,) records of :func:`fixed_layout` from (N,) columns: N messages encoded at once
    (``.tobytes()`` of record i is message i)."""
    dtype = fixed_layout(msg)
    n = len(next(iter(columns.values())))
    rec = np.empty(n, dtype)
    for name, key in _tags(msg).items():
        rec[f"tag_{name}"] = np.frombuffer(key, np.uint8) if len(key) > 1 else key[0]
        rec[name] = columns[name]
    return rec


def decode_fixed(msg: MessageType, data: bytes) -> np.ndarray | None:
    """Decode back-to-back messages laid out as :func:`fixed_layout`; None if ``data`` is not in
    that layout (the caller then decodes message by message)."""
    dtype = fixed_layout(msg)
    if len(data) % dtype.itemsize:
        return None
    rec = np.frombuffer(data, dtype)
    for name, key in _tags(msg).items():
        want = np.frombuffer(key, np.uint8) if len(key) > 1 else key[0]
        if (rec[f"tag_{name}"] != want).any():
            return None
    return rec


# --------------------------------------------------------------------------- many messages


@dataclass(frozen=True, slots=True)
class Ragged:
    """N variable-length byte strings in one buffer: string i is
    ``data[offsets[i]:offsets[i + 1]]`` (``offsets`` (N + 1,) int64, from 0)."""

    data: np.ndarray
    offsets: np.ndarray

    @property
    def n(self) -> int:
        return int(self.offsets.shape[0]) - 1

    @property
    def lengths(self) -> np.ndarray:
        return np.diff(self.offsets)

    def __getitem__(self, i: int) -> bytes:
        return self.data[self.offsets[i] : self.offsets[i + 1]].tobytes()

    def take(self, index: np.ndarray) -> Ragged:
        """The strings ``index`` (M,), in that order."""
        index = np.asarray(index, dtype=np.int64)
        lengths = self.lengths[index]
        total = int(lengths.sum())
        starts = self.offsets[index]
        out_off = np.zeros(index.shape[0] + 1, np.int64)
        np.cumsum(lengths, out=out_off[1:])
        idx = np.repeat(starts - out_off[:-1], lengths) + np.arange(total)
        return Ragged(self.data[idx], out_off)

    @classmethod
    def of(cls, data: np.ndarray, lengths: np.ndarray) -> Ragged:
        offsets = np.zeros(len(lengths) + 1, np.int64)
        np.cumsum(lengths, out=offsets[1:])
        return cls(np.ascontiguousarray(data, dtype=np.uint8), offsets)

    @classmethod
    def same(cls, value: bytes, n: int) -> Ragged:
        """``value`` N times."""
        data = np.tile(np.frombuffer(value, np.uint8), n)
        return cls.of(data, np.full(n, len(value), np.int64))

    @classmethod
    def strings(cls, values: object) -> Ragged:
        """The UTF-8 bytes of N strings (a numpy string array or a sequence of str), with
        numpy's vectorised string functions."""
        arr = np.asarray(values, dtype=np.str_)
        if arr.size == 0:
            return cls(np.zeros(0, np.uint8), np.zeros(1, np.int64))
        raw = np.strings.encode(arr, "utf-8")
        lengths = np.strings.str_len(raw).astype(np.int64)
        width = raw.dtype.itemsize
        if width == 0:
            return cls(np.zeros(0, np.uint8), np.zeros(arr.size + 1, np.int64))
        table = np.frombuffer(raw.tobytes(), np.uint8).reshape(arr.size, width)
        return cls.of(table[np.arange(width)[None, :] < lengths[:, None]], lengths)

    @classmethod
    def rows(cls, table: np.ndarray, counts: np.ndarray) -> Ragged:
        """The first ``counts[i]`` items (each ``table.shape[2:]`` little-endian values) of row i
        of ``table`` (N, W, ...), as bytes."""
        table = np.ascontiguousarray(table)
        n, w = table.shape[:2]
        per = int(np.prod(table.shape[2:], dtype=np.int64))
        item = table.dtype.itemsize * per
        flat = table.reshape(n * w * per).view(np.uint8).reshape(n, w * item)
        keep = np.arange(w * item)[None, :] < (np.asarray(counts) * item)[:, None]
        return cls.of(flat[keep], np.asarray(counts, dtype=np.int64) * item)


def _varints(values: np.ndarray) -> Ragged:
    """The base-128 varints of (N,) values (uint64 bit patterns: negative int64 as two's
    complement, as :func:`varint`)."""
    v = np.ascontiguousarray(np.asarray(values).astype(np.int64).view(np.uint64))
    out = np.empty(10 * v.shape[0], np.uint8)
    lengths = np.empty(v.shape[0], np.int64)
    used = _put_varints(v, out, lengths)
    return Ragged.of(out[:used], lengths)


@numba.njit(cache=True, nogil=True)
def put_varint(out, p, value):  # pragma: no cover (compiled)
    """The varint of ``value`` (an unsigned or non-negative integer) at ``out[p]`` (uint8);
    returns the position after it."""
    v = np.uint64(value)
    while v >= np.uint64(0x80):
        out[p] = np.uint8((v & np.uint64(0x7F)) | np.uint64(0x80))
        v = v >> np.uint64(7)
        p += 1
    out[p] = np.uint8(v)
    return p + 1


@numba.njit(cache=True, nogil=True)
def _put_varints(values, out, lengths):  # pragma: no cover (compiled)
    p = 0
    for i in range(values.shape[0]):
        q = put_varint(out, p, values[i])
        lengths[i] = q - p
        p = q
    return p


def concat(parts: list[Ragged]) -> Ragged:
    """String i of the result is the concatenation of string i of every part, in order."""
    n = parts[0].n
    src = np.concatenate([p.data[p.offsets[0] : p.offsets[-1]] for p in parts])
    starts = np.empty((len(parts), n), np.int64)
    lengths = np.empty((len(parts), n), np.int64)
    base = 0
    for k, p in enumerate(parts):
        starts[k] = p.offsets[:-1] - p.offsets[0] + base
        lengths[k] = p.lengths
        base += int(p.offsets[-1] - p.offsets[0])
    out = Ragged.of(np.empty(base, np.uint8), lengths.sum(axis=0))
    _gather(src, starts, lengths, out.data)
    return out


@numba.njit(cache=True, nogil=True)
def copy_bytes(src, lo, n, out, p):  # pragma: no cover (compiled)
    """``src[lo:lo + n]`` into ``out`` at ``p`` (uint8 arrays); returns ``p + n``. Unsigned
    indices, so that numba adds no wraparound test and LLVM vectorises the loop: 0.35 ns for
    42 bytes, against 18 with int64 indices and 11 for a slice assignment (numba 0.68)."""
    s = np.uint64(lo)
    d = np.uint64(p)
    for k in range(np.uint64(n)):
        out[d + k] = src[s + k]
    return p + n


@numba.njit(cache=True, nogil=True)
def _gather(src, starts, lengths, out):  # pragma: no cover (compiled)
    """``out`` = for each string i, for each part k: ``src[starts[k, i]:][:lengths[k, i]]``.
    A batch's RunInfo messages (2 000 runs, 37 parts) took 2.9-4.4 ms with a numpy fancy index
    per part, 0.5-0.9 ms with this."""
    d = 0
    for i in range(starts.shape[1]):
        for k in range(starts.shape[0]):
            d = copy_bytes(src, starts[k, i], lengths[k, i], out, d)


def length_delimited(number: int, payload: Ragged) -> Ragged:
    """Field ``number`` (wire type LEN) holding each payload: tag, varint length, payload."""
    return concat(
        [Ragged.same(tag(number, WIRE_LEN), payload.n), _varints(payload.lengths), payload]
    )


def encode_many(msg: MessageType, values: dict[str, object], n: int) -> Ragged:
    """N flat messages at once, laid out as :func:`encode` lays out each (every field, in
    field order, scalars written even when zero): ``values[name]`` is a scalar or string
    shared by all (or a list of str for a repeated string field), or per message: an (N,)
    array (of str for a string field), an (N, K) array for a repeated numeric field, or a
    :class:`Ragged` of the fields' payloads (the packed values' bytes, or a string's)."""
    if n == 0:
        return Ragged(np.zeros(0, np.uint8), np.zeros(1, np.int64))
    parts: list[Ragged] = []
    for name, kind, repeated, key in _plan(msg):
        try:
            value = values[name]
        except KeyError:
            raise KeyError(f"{msg.full_name}: no value for field {name!r}") from None
        if isinstance(value, Ragged):
            if kind == "string" or repeated:
                parts.append(length_delimited(_field_number(msg, name), value))
                continue
            raise TypeError(f"{msg.full_name}.{name}: a Ragged for a scalar field")
        shared = np.ndim(value) == 0 or (repeated and kind == "string" and _is_str_list(value))
        if shared:
            one = encode(MessageType(msg.full_name, (msg.field(name),)), {name: value})
            parts.append(Ragged.same(one, n))
            continue
        arr = np.asarray(value)
        if repeated:
            if kind not in _NUMPY:
                raise TypeError(f"{msg.full_name}.{name}: per-message repeated {kind}")
            arr = np.ascontiguousarray(arr, dtype=_NUMPY[kind]).reshape(n, -1)
            payload = Ragged.rows(arr, np.full(n, arr.shape[1], np.int64))
            parts.append(length_delimited(_field_number(msg, name), payload))
        elif kind == "string":
            parts.append(length_delimited(_field_number(msg, name), Ragged.strings(arr)))
        elif kind in _PACK:
            rec = np.empty(n, np.dtype([("k", "u1", (len(key),)), ("v", _NUMPY_SCALAR[kind])]))
            rec["k"] = np.frombuffer(key, np.uint8)
            rec["v"] = arr
            parts.append(Ragged.of(rec.view(np.uint8), np.full(n, rec.dtype.itemsize)))
        elif kind in ("uint32", "uint64", "int32", "int64", "bool"):
            parts.append(Ragged.same(key, n))
            parts.append(_varints(arr.astype(np.int64) if kind != "uint64" else arr))
        else:
            raise TypeError(f"{msg.full_name}.{name}: unsupported type {kind}")
    return concat(parts)


_NUMPY_SCALAR = {"double": "<f8", "fixed64": "<u8", "fixed32": "<u4"}


def _is_str_list(value: object) -> bool:
    return isinstance(value, list | tuple) and all(isinstance(v, str) for v in value)


@functools.cache
def _numbers(msg: MessageType) -> dict[str, int]:
    return {f.name: f.number for f in msg.fields}


def _field_number(msg: MessageType, name: str) -> int:
    return _numbers(msg)[name]
