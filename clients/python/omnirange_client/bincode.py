"""bincode 2, standard configuration (what omnirange's `proto::encode` writes).

The rules are in `proto/WIRE.md`: varint integers (tags 251 u16, 252 u32, 253 u64), zig-zag
for signed ones, raw `u8` / `i8`, little-endian IEEE floats, length-prefixed strings and
vectors, `Option` as 0 / 1 + value, enums as a varint variant index then the fields.
"""

import math
import struct


class DecodeError(ValueError):
    """A payload that is not the message it claims to be; the text names what and where."""


_TAGS = {251: ("<H", 2), 252: ("<I", 4), 253: ("<Q", 8)}
_VARINT_LIMIT = {"u16": 1 << 16, "u32": 1 << 32, "u64": 1 << 64}


class Reader:
    """Reads bincode values from `data`, tracking the offset for error messages."""

    def __init__(self, data: bytes, offset: int = 0):
        self.data = memoryview(data)
        self.offset = offset

    def _take(self, n: int, what: str) -> memoryview:
        if n < 0 or self.offset + n > len(self.data):
            raise DecodeError(f"truncated: {what} needs {n} bytes at offset {self.offset}, {len(self.data) - self.offset} left")
        out = self.data[self.offset : self.offset + n]
        self.offset += n
        return out

    def varint(self, kind: str = "u64", what: str = "integer") -> int:
        first = self._take(1, what)[0]
        if first < 251:
            return first
        if first not in _TAGS:
            raise DecodeError(f"{what}: varint tag {first} at offset {self.offset - 1} (251-253 expected)")
        fmt, size = _TAGS[first]
        value = struct.unpack(fmt, self._take(size, what))[0]
        if value >= _VARINT_LIMIT[kind]:
            raise DecodeError(f"{what}: {value} does not fit a {kind}")
        return value

    def signed(self, what: str = "integer") -> int:
        z = self.varint("u64", what)
        return (z >> 1) ^ -(z & 1)

    def u8(self, what: str = "u8") -> int:
        return self._take(1, what)[0]

    def i8(self, what: str = "i8") -> int:
        return struct.unpack("<b", self._take(1, what))[0]

    def boolean(self, what: str = "bool") -> bool:
        b = self.u8(what)
        if b > 1:
            raise DecodeError(f"{what}: bool byte {b} at offset {self.offset - 1}")
        return b == 1

    def f32(self, what: str = "f32") -> float:
        return struct.unpack("<f", self._take(4, what))[0]

    def f64(self, what: str = "f64") -> float:
        return struct.unpack("<d", self._take(8, what))[0]

    def length(self, what: str) -> int:
        n = self.varint("u64", what + " length")
        if n > len(self.data) - self.offset:
            raise DecodeError(f"truncated: {what} claims {n} items at offset {self.offset}, {len(self.data) - self.offset} bytes left")
        return n

    def string(self, what: str = "string") -> str:
        raw = self._take(self.length(what), what)
        try:
            return bytes(raw).decode("utf-8")
        except UnicodeDecodeError as e:
            raise DecodeError(f"{what}: not UTF-8 ({e})") from None

    def f32_vec(self, what: str) -> list:
        n = self.length(what)
        return list(struct.unpack(f"<{n}f", self._take(4 * n, what)))

    def f64_vec(self, what: str) -> list:
        n = self.length(what)
        return list(struct.unpack(f"<{n}d", self._take(8 * n, what)))

    def u8_vec(self, what: str) -> list:
        return list(self._take(self.length(what), what))

    def i8_vec(self, what: str) -> list:
        n = self.length(what)
        return list(struct.unpack(f"<{n}b", self._take(n, what)))

    def option_tag(self, what: str) -> bool:
        tag = self.u8(what)
        if tag > 1:
            raise DecodeError(f"{what}: Option tag {tag} at offset {self.offset - 1}")
        return tag == 1


class Writer:
    """Writes bincode values (the shortest varint form, as Rust's bincode does)."""

    def __init__(self):
        self.out = bytearray()

    def bytes(self) -> bytes:
        return bytes(self.out)

    def varint(self, value: int) -> None:
        if value < 0:
            raise ValueError(f"varint of a negative number {value}")
        if value < 251:
            self.out.append(value)
        elif value < 1 << 16:
            self.out += b"\xfb" + struct.pack("<H", value)
        elif value < 1 << 32:
            self.out += b"\xfc" + struct.pack("<I", value)
        elif value < 1 << 64:
            self.out += b"\xfd" + struct.pack("<Q", value)
        else:
            raise ValueError(f"{value} does not fit a u64")

    def signed(self, value: int) -> None:
        self.varint((value << 1) ^ (value >> 63) if value < 0 else value << 1)

    def u8(self, value: int) -> None:
        self.out.append(value)

    def i8(self, value: int) -> None:
        self.out += struct.pack("<b", value)

    def boolean(self, value: bool) -> None:
        self.out.append(1 if value else 0)

    def f32(self, value: float) -> None:
        self.out += struct.pack("<f", value)

    def f64(self, value: float) -> None:
        self.out += struct.pack("<d", value)

    def string(self, value: str) -> None:
        raw = value.encode("utf-8")
        self.varint(len(raw))
        self.out += raw

    def f32_vec(self, values) -> None:
        self.varint(len(values))
        self.out += struct.pack(f"<{len(values)}f", *values)

    def u8_vec(self, values) -> None:
        self.varint(len(values))
        self.out += bytes(values)


def finite(value: float, what: str) -> float:
    if not math.isfinite(value):
        raise DecodeError(f"invalid field {what}: {value} is not finite")
    return value
