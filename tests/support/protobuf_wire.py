"""Protocol Buffers' wire format, read by hand: the Foxglove SDK encodes its messages as protobuf and this
environment has no protobuf library, so the live tests decode the bytes the way the format defines them
(varints and length-delimited fields) and take the field numbers from the schema's own descriptor."""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from mcap.records import Schema

__all__ = ["as_bytes", "as_int", "decode", "descriptor", "field_numbers", "message"]


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        b = buf[i]
        i += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return value, i


def decode(buf: bytes) -> dict[int, list[int | bytes]]:
    """Field number -> its values (ints for varints and fixed-width numbers, bytes for length-delimited)."""
    out: dict[int, list[int | bytes]] = {}
    i = 0
    while i < len(buf):
        tag, i = _varint(buf, i)
        number, wire = tag >> 3, tag & 7
        value: int | bytes
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire == 1:
            value = struct.unpack_from("<Q", buf, i)[0]
            i += 8
        elif wire == 5:
            value = struct.unpack_from("<I", buf, i)[0]
            i += 4
        elif wire == 2:
            n, i = _varint(buf, i)
            value = bytes(buf[i : i + n])
            i += n
        else:
            raise ValueError(f"wire type {wire} at byte {i}")
        out.setdefault(number, []).append(value)
    return out


def as_bytes(value: int | bytes) -> bytes:
    """A length-delimited value (a string, packed numbers or a sub-message) of :func:`decode`'s output."""
    if not isinstance(value, bytes):
        raise TypeError(f"expected a length-delimited field, got the number {value}")
    return value


def as_int(value: int | bytes) -> int:
    """A varint or fixed-width value of :func:`decode`'s output."""
    if not isinstance(value, int):
        raise TypeError(f"expected a number field, got the bytes {value!r}")
    return value


def descriptor(schema: Schema | None) -> bytes:
    """The FileDescriptorSet of an MCAP message's protobuf schema (every Foxglove channel has one)."""
    if schema is None:
        raise ValueError("an MCAP message without a schema: nothing to decode it with")
    return schema.data


def field_numbers(descriptor_set: bytes, message_name: str) -> dict[str, int]:
    """Field name -> number of message ``message_name`` (e.g. ``PointCloud``) in a FileDescriptorSet."""
    for file_bytes in decode(descriptor_set).get(1, []):  # FileDescriptorSet.file
        for msg in decode(as_bytes(file_bytes)).get(4, []):  # FileDescriptorProto.message_type
            d = decode(as_bytes(msg))
            if d[1][0] == message_name.encode():  # DescriptorProto.name
                fields = [decode(as_bytes(f)) for f in d.get(2, [])]
                return {as_bytes(f[1][0]).decode(): as_int(f[3][0]) for f in fields}
    raise KeyError(message_name)


def message(buf: bytes, descriptor_set: bytes, message_name: str) -> dict[str, list[int | bytes]]:
    """``buf`` decoded into field name -> values, names from the descriptor."""
    names = {v: k for k, v in field_numbers(descriptor_set, message_name).items()}
    return {names.get(k, str(k)): v for k, v in decode(buf).items()}
