"""The glTF 2.0 data layer: a ``.gltf``/``.glb`` file as its JSON document (plain ``dict``s,
the spec's own model) with its buffers resolved, and accessors read as numpy views.

Reading is proportional to what is used: ``json.loads`` of the JSON chunk (a few ms for a
real rig, where a dataclass decoder takes hundreds) and accessors decoded only when asked.

Everything is untrusted (DESIGN.md "Readers validate before they trust"). The container: a
GLB's declared length must be the file's and its chunks must lie inside it; the JSON may
nest at most :data:`MAX_JSON_DEPTH` levels (checked on the bytes before parsing, so no
parser recursion runs away) and holds no ``NaN``/``Infinity`` and no number beyond a
double. Resources: a buffer or image URI is either a base64 ``data:`` URI or a relative
reference to a regular file inside the asset's own folder — no absolute path, no scheme
(``file:``, ``http:``), no ``..`` or symlink that leaves the folder, no device or FIFO —
and no resource larger than the file size limit (:class:`~sketchanim.engine.limits.Limits`).
Accessors: every offset, stride and count is checked against the buffer view and the view
against its buffer before a byte is read. Each failure is an :class:`InputError` whose
``where`` names the element as a JSON path (``accessors[3]``, ``buffers[0]``,
``GLB chunk 1``). The checks of the rest of the document are :mod:`.gltf_checks`'.
"""

from __future__ import annotations

import base64
import binascii
import json
import os
import re
import stat
import struct
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits, check_limit

#: The largest texture the USD material reader reads (bytes); glTF resources are bounded
#: by ``Limits.max_file_bytes`` instead.
MAX_RESOURCE_BYTES = 1 << 30
#: The deepest nesting of arrays and objects a glTF JSON may have. The schema itself needs
#: about eight levels (``materials[0].extensions.KHR_x.texture.extensions.KHR_y.offset``);
#: the rest is for ``extras``.
MAX_JSON_DEPTH = 100
GLB_MAGIC = b"glTF"
GLB_JSON = b"JSON"
GLB_BIN = b"BIN\x00"
GLB_HEADER = 12  # magic, version, length
CHUNK_HEADER = 8  # length, type

COMPONENT_DTYPES = {
    5120: np.dtype("<i1"),
    5121: np.dtype("<u1"),
    5122: np.dtype("<i2"),
    5123: np.dtype("<u2"),
    5125: np.dtype("<u4"),
    5126: np.dtype("<f4"),
}
TYPE_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
FLOAT = 5126
UNSIGNED_BYTE = 5121
UNSIGNED_SHORT = 5123
UNSIGNED_INT = 5125

_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.\-]*):")
#: A character that cannot be in base64 data, or padding before its end.
_NOT_BASE64 = re.compile(r"[^A-Za-z0-9+/=]|=+(?=[^=])")
#: Digits in a row of a JSON number beyond a double (10³⁰⁸ is the largest one).
_MAX_DIGITS = 309


@dataclass
class GltfDocument:
    """A parsed glTF asset.

    Attributes
    ----------
    json : dict
        The JSON document as parsed; never mutated (writers work on a copy).
    buffers : list of bytes
        The bytes of every buffer, in ``buffers`` order (GLB chunk, data URI or file).
    images : dict int -> bytes
        The bytes of images referenced by a file URI (data URIs and bufferViews stay in the
        document and buffers).
    folder : Path or None
        Where relative URIs resolved (None when read from memory).
    files : list of str
        The files read besides the asset itself (external buffers and images), resolved.
    """

    json: dict[str, Any]
    buffers: list[bytes]
    images: dict[int, bytes] = field(default_factory=dict)
    folder: Path | None = None
    files: list[str] = field(default_factory=list)

    def objects(self, key: str) -> list[dict[str, Any]]:
        """A top-level array of objects (``nodes``, ``accessors``, …), empty when absent."""
        return objects_of(self.json, key)

    def accessor(self, index: Any, what: str = "") -> NDArray[Any]:
        """Accessor ``index`` as a ``(count, width)`` array (see :func:`read_accessor`)."""
        return read_accessor(self, index, what)


def objects_of(document: dict[str, Any], key: str, where: str = "") -> list[dict[str, Any]]:
    """``document[key]``, an array of objects (empty when absent); ``where`` is the path of
    ``document`` (``animations[0]``), empty for the top level."""
    value = document.get(key, [])
    path = f"{where}.{key}" if where else key
    if not isinstance(value, list):
        raise InputError(f"is {json_kind(value)}, not an array of objects", where=path)
    for i, item in enumerate(value):
        if not isinstance(item, dict):
            raise InputError(f"is {json_kind(item)}, not an object", where=f"{path}[{i}]")
    return value


def index_in(value: Any, count: int, what: str, *, where: str | None = None) -> int:
    """``value`` as an index into an array of ``count`` elements, or an InputError."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < count:
        raise InputError(
            f"{what} is {json_shown(value)}, which names nothing (there are {count})", where=where
        )
    return value


def json_kind(value: Any) -> str:
    """What a JSON value is, for a message: ``a string``, ``the number 3``, ``null``."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"{str(value).lower()}"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    return "an object"


def json_shown(value: Any) -> str:
    """A JSON value in a message: numbers and short strings as they are, else their kind."""
    if isinstance(value, (int, float)) or value is None:
        return repr(value)
    if isinstance(value, str) and len(value) <= 40:
        return repr(value)
    return json_kind(value)


# parsing ----------------------------------------------------------------------------------


def parse_gltf(
    data: bytes, *, folder: Path | None = None, limits: Limits = DEFAULT_LIMITS
) -> GltfDocument:
    """A :class:`GltfDocument` from the bytes of a ``.gltf`` or ``.glb`` file, its external
    resources read from ``folder`` under the rules of the module docstring (the rest of the
    document is checked by :func:`.gltf_checks.check_document`)."""
    document, bin_chunk = _split_container(data)
    asset = document.get("asset")
    if asset is not None and not isinstance(asset, dict):
        raise InputError(f"is {json_kind(asset)}, not an object", where="asset")
    version = asset.get("version") if isinstance(asset, dict) else None
    if version is not None and not isinstance(version, str):
        raise InputError(f"is {json_kind(version)}, not a string", where="asset.version")
    if isinstance(version, str) and not version.startswith("2"):
        raise InputError(f"is glTF {version}; sketchanim reads glTF 2.0")
    files: list[str] = []
    buffers = _read_buffers(document, bin_chunk, folder, files, limits)
    images: dict[int, bytes] = {}
    for i, image in enumerate(objects_of(document, "images")):
        where = f"images[{i}]"
        uri = image.get("uri")
        if uri is None:
            continue
        if not isinstance(uri, str):
            raise InputError(f"uri is {json_kind(uri)}, not a string", where=where)
        if uri.startswith("data:"):
            decode_data_uri(uri, where, limits)  # checked now, decoded again if drawn
        else:
            images[i] = read_resource(uri, folder, where, files, limits)
    return GltfDocument(document, buffers, images, folder, files)


def _split_container(data: bytes) -> tuple[dict[str, Any], bytes | None]:
    """The JSON document and the GLB binary chunk (None for a ``.gltf``)."""
    bin_chunk = None
    if data[:4] == GLB_MAGIC:
        text, bin_chunk = _glb_chunks(data)
    else:
        text = data
    return parse_json(text), bin_chunk


def _glb_chunks(data: bytes) -> tuple[bytes, bytes | None]:
    """The JSON chunk and the BIN chunk (None when absent) of a GLB's bytes, every length
    checked against the file's."""
    if len(data) < GLB_HEADER:
        raise InputError(
            f"is not a valid GLB file: truncated header ({len(data)} of {GLB_HEADER} bytes)"
        )
    _, version, total = struct.unpack_from("<4sII", data, 0)
    if version != 2:
        raise InputError(f"is a GLB file of version {version}; sketchanim reads version 2")
    if total > len(data):
        raise InputError(
            f"declares {total} bytes, but the file holds {len(data)}: a truncated GLB file",
            where="GLB header",
        )
    if total < GLB_HEADER + CHUNK_HEADER:
        raise InputError(
            f"declares {total} bytes, too few for a JSON chunk (the file holds {len(data)})",
            where="GLB header",
        )
    if total < len(data):
        raise InputError(
            f"declares {total} bytes, but the file holds {len(data)}", where="GLB header"
        )
    chunks: list[tuple[bytes, bytes]] = []
    offset = GLB_HEADER
    while offset < total:
        where = f"GLB chunk {len(chunks)}"
        if offset + CHUNK_HEADER > total:
            raise InputError(
                f"starts at byte {offset} but its 8-byte header runs past the end "
                f"({total} bytes): a truncated GLB file",
                where=where,
            )
        length, kind = struct.unpack_from("<I4s", data, offset)
        start = offset + CHUNK_HEADER
        if length > total - start:
            raise InputError(
                f"({_chunk_name(kind)}) declares {length} bytes, but only {total - start} "
                "remain in the file: a truncated GLB file",
                where=where,
            )
        chunks.append((kind, data[start : start + length]))
        offset = start + length
    if chunks[0][0] != GLB_JSON:
        raise InputError(
            f"is {_chunk_name(chunks[0][0])}; a GLB file starts with its JSON chunk",
            where="GLB chunk 0",
        )
    binary = [c for k, c in chunks[1:] if k == GLB_BIN]
    if len(binary) > 1:
        raise InputError("has two BIN chunks; a GLB file has at most one")
    return chunks[0][1], binary[0] if binary else None


def _chunk_name(kind: bytes) -> str:
    return repr(kind.decode("latin-1").rstrip("\x00")) + " chunk"


def parse_json(text: bytes) -> dict[str, Any]:
    """The JSON object of a glTF document: UTF-8 (a BOM allowed), nested at most
    :data:`MAX_JSON_DEPTH` levels, with no ``NaN``/``Infinity`` and no number too large
    for a double (both checked on the bytes first, so the parser neither recurses nor
    calls back per number)."""
    _check_numbers_and_depth(text)
    try:
        document = json.loads(text.decode("utf-8-sig"), parse_constant=_refuse_constant)
    except UnicodeDecodeError as err:
        raise InputError(
            f"is not a valid glTF file: not UTF-8 ({err.reason} at byte {err.start})"
        ) from None
    except json.JSONDecodeError as err:
        raise InputError(f"is not a valid glTF file: {err}") from None
    except RecursionError:  # the depth check keeps this from happening; a last guard
        raise InputError("is not a valid glTF file: its JSON nests too deeply") from None
    if not isinstance(document, dict):
        kind = json_kind(document)
        raise InputError(f"is not a valid glTF file: its JSON is {kind}, not an object")
    return document


def _check_numbers_and_depth(text: bytes) -> None:
    """Refuse JSON nested deeper than :data:`MAX_JSON_DEPTH` and numbers beyond a double,
    from its bytes, in linear time with numpy (a regex over strings can take quadratic
    time on a hostile run of escaped quotes): strings found from their unescaped quotes,
    then digit runs and brackets counted outside them; only the rare number with a large
    exponent is parsed."""
    raw = np.frombuffer(text, dtype=np.uint8)
    outside = _outside_strings(raw)
    _check_numbers(text, raw, outside)
    where = np.flatnonzero(
        ((raw == 0x5B) | (raw == 0x7B) | (raw == 0x5D) | (raw == 0x7D)) & outside
    )
    if len(where) <= MAX_JSON_DEPTH:
        return  # too few brackets to nest that deep
    step = np.where((raw[where] == 0x5B) | (raw[where] == 0x7B), 1, -1).astype(np.int32)
    deep = np.flatnonzero(np.cumsum(step) > MAX_JSON_DEPTH)
    if len(deep):
        raise InputError(
            f"is not a valid glTF file: its JSON nests deeper than {MAX_JSON_DEPTH} levels "
            f"(at byte {int(where[deep[0]])})"
        )


def _runs(mask: NDArray[np.bool_]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The starts and ends (exclusive) of the runs of True in ``mask``."""
    edges = np.diff(mask.astype(np.int8), prepend=np.int8(0), append=np.int8(0))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def _outside_strings(raw: NDArray[np.uint8]) -> NDArray[np.bool_]:
    """Which bytes of JSON lie outside its strings (a string's quotes are inside): a quote
    is escaped when an odd run of backslashes ends just before it."""
    quotes = np.flatnonzero(raw == 0x22)
    slash_starts, slash_ends = _runs(raw == 0x5C)
    k = np.minimum(np.searchsorted(slash_ends, quotes), max(len(slash_ends) - 1, 0))
    if len(slash_ends):
        escaped = (slash_ends[k] == quotes) & ((slash_ends[k] - slash_starts[k]) % 2 == 1)
        quotes = quotes[~escaped]
    toggles = np.zeros(len(raw) + 1, dtype=np.int8)
    toggles[quotes[0::2]] = 1  # opening quotes
    toggles[quotes[1::2] + 1] = -1  # just after closing quotes
    return np.cumsum(toggles[:-1], dtype=np.int8) == 0


def _check_numbers(text: bytes, raw: NDArray[np.uint8], outside: NDArray[np.bool_]) -> None:
    """Refuse a number of 309 or more digits in a row, or one whose positive exponent makes
    it infinite (``1e400``, ``123456789012e299``). Each number's decimal magnitude is
    worked out from its digit runs with numpy; only one of magnitude 308 or more (at the
    edge of a double) is parsed."""
    starts, ends = _runs((raw >= 0x30) & (raw <= 0x39) & outside)
    lengths = ends - starts
    if len(lengths) and lengths.max() >= _MAX_DIGITS:
        raise InputError(
            f"is not a valid glTF file: its JSON holds a number of {int(lengths.max())} digits, "
            "beyond a double"
        )
    # Runs of digits that are positive exponents: after 'e', 'E', 'e+' or 'E+', with a
    # mantissa run just before the mark.
    plus = (starts >= 2) & (raw[np.maximum(starts - 1, 0)] == 0x2B)
    mark_at = starts - 1 - plus
    mark = raw[np.maximum(mark_at, 0)]
    exponents = np.flatnonzero(
        (starts >= 2) & ((mark == 0x65) | (mark == 0x45)) & (np.arange(len(starts)) >= 1)
    )
    exponents = exponents[ends[exponents - 1] == mark_at[exponents]]
    if not len(exponents):
        return
    # The exponent's value (a long run, leading zeros or not, is taken as large).
    first = starts[exponents]
    size = lengths[exponents]
    value = np.zeros(len(exponents), dtype=np.int64)
    for i in range(3):
        digit = raw[np.minimum(first + i, len(raw) - 1)].astype(np.int64) - 0x30
        value = np.where(size > i, value * 10 + digit, value)
    value = np.where(size > 3, 10_000, value)
    # The mantissa: its integer run (the run just before a '.', or the run before the
    # mark). A '.' with no digits right before it (not JSON, which the parser refuses)
    # begins the number itself.
    last = exponents - 1
    dot = (starts[last] >= 1) & (raw[np.maximum(starts[last] - 1, 0)] == 0x2E)
    joined = dot & (last >= 1) & (ends[np.maximum(last - 1, 0)] == starts[last] - 1)
    whole = np.where(joined, last - 1, last)
    zero = (lengths[whole] == 1) & (raw[starts[whole]] == 0x30)
    magnitude = np.where(zero, value - 1, value + lengths[whole] - 1)
    edge = magnitude >= 308
    begins = starts[whole[edge]] - (dot & ~joined)[edge]
    begins = begins - ((begins >= 1) & (raw[np.maximum(begins - 1, 0)] == 0x2D))
    for begin, stop in zip(begins.tolist(), ends[exponents[edge]].tolist(), strict=True):
        if not np.isfinite(float(text[begin:stop])):
            number = text[begin:stop]
            shown = number.decode() if len(number) <= 40 else number[:37].decode() + "..."
            raise InputError(
                f"is not a valid glTF file: its JSON number {shown} is beyond a double"
            )


def _refuse_constant(name: str) -> float:
    raise InputError(f"is not a valid glTF file: its JSON holds {name}, which JSON does not have")


def _read_buffers(
    document: dict[str, Any],
    bin_chunk: bytes | None,
    folder: Path | None,
    files: list[str],
    limits: Limits,
) -> list[bytes]:
    out = []
    for i, buffer in enumerate(objects_of(document, "buffers")):
        where = f"buffers[{i}]"
        length = buffer.get("byteLength")
        if isinstance(length, bool) or not isinstance(length, int) or length < 0:
            raise InputError(
                f"byteLength is {json_shown(length)}, not a non-negative integer", where=where
            )
        check_limit(limits, "max_file_bytes", length, what="its byteLength", where=where)
        uri = buffer.get("uri")
        if uri is None:
            if i != 0 or bin_chunk is None:
                raise InputError("has no uri and is not the GLB binary chunk", where=where)
            raw = bin_chunk
        elif not isinstance(uri, str):
            raise InputError(f"uri is {json_kind(uri)}, not a string", where=where)
        elif uri.startswith("data:"):
            raw = decode_data_uri(uri, where, limits)
        else:
            raw = read_resource(uri, folder, where, files, limits)
        if len(raw) < length:
            raise InputError(
                f"holds {len(raw)} bytes, fewer than its byteLength {length}", where=where
            )
        out.append(raw)
    return out


def decode_data_uri(uri: str, where: str, limits: Limits = DEFAULT_LIMITS) -> bytes:
    """The bytes of a base64 ``data:`` URI (``where`` names its buffer or image)."""
    header, comma, payload = uri.partition(",")
    if not comma or not header.endswith(";base64"):
        raise InputError("has a data URI that is not base64", where=where)
    check_limit(limits, "max_file_bytes", len(payload) // 4 * 3, what="its data URI", where=where)
    bad = _NOT_BASE64.search(payload)
    if bad:
        reason = f"{bad.group()!r} at character {bad.start()} of its data is not base64"
    elif len(payload) % 4:
        reason = f"its data is {len(payload)} characters, not a multiple of 4"
    else:
        try:
            return base64.b64decode(payload, validate=True)
        except (binascii.Error, ValueError):
            reason = "its padding is misplaced"
    raise InputError(f"has a malformed base64 data URI: {reason}", where=where)


def read_resource(
    uri: str, folder: Path | None, where: str, files: list[str], limits: Limits = DEFAULT_LIMITS
) -> bytes:
    """The bytes of the file a relative ``uri`` names inside ``folder``, under the rules of
    the module docstring (``where`` names the buffer or image); its resolved path is
    appended to ``files``."""
    shown = uri if len(uri) <= 80 else uri[:77] + "..."
    label = f"URI {shown!r}"
    scheme = _SCHEME.match(uri)
    if scheme:
        raise InputError(
            f"{label} uses the '{scheme.group(1)}:' scheme; sketchanim reads "
            "only data: URIs and files inside the asset's folder",
            where=where,
        )
    relative = urllib.parse.unquote(uri)
    if "\x00" in relative or relative.startswith(("/", "\\")):
        raise InputError(
            f"{label} is an absolute path; sketchanim reads only files inside the asset's folder",
            where=where,
        )
    if folder is None:
        raise InputError(f"{label} names a file, but the asset was read from memory", where=where)
    root = Path(os.path.realpath(folder))
    target = Path(os.path.realpath(root / relative))
    if target != root and root not in target.parents:
        raise InputError(f"{label} points outside the asset's folder", where=where)
    try:
        # Non-blocking, so a FIFO planted in the folder cannot hang the open.
        fd = os.open(target, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise InputError(f"{label}: no such file", where=where) from None
    except OSError as err:
        raise InputError(f"{label}: cannot read: {err.strerror}", where=where) from None
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode) or info.st_size > limits.max_file_bytes:
        os.close(fd)
        if not stat.S_ISREG(info.st_mode):
            raise InputError(f"{label} is not a regular file", where=where)
        check_limit(limits, "max_file_bytes", info.st_size, what=f"its file {shown!r}", where=where)
    with os.fdopen(fd, "rb") as handle:
        data = handle.read(info.st_size)
    files.append(str(target))
    return data


# accessors --------------------------------------------------------------------------------


@dataclass(frozen=True)
class AccessorLayout:
    """Where an accessor's elements lie, checked: ``count`` elements of ``width``
    components of ``dtype``, element ``k`` at byte ``start + k * stride`` of ``data``
    (None: the accessor has no bufferView, its elements are zeros)."""

    dtype: np.dtype[Any]
    width: int
    count: int
    element: int  # bytes of one element, the column padding of small matrices included
    data: bytes | None
    start: int
    stride: int

    def rows(self) -> NDArray[Any]:
        """The elements ``(count, width)`` as a read-only view of the buffer (zeros when
        there is no buffer view). Only for layouts whose elements are unpadded."""
        if self.data is None:
            return np.zeros((self.count, self.width), dtype=self.dtype)
        return np.ndarray(
            shape=(self.count, self.width),
            dtype=self.dtype,
            buffer=self.data,
            offset=self.start,
            strides=(self.stride, self.dtype.itemsize),
        )


def accessor_layout(document: GltfDocument, index: int) -> AccessorLayout:
    """The checked layout of accessor ``index`` (an index in range): its componentType and
    type known, its count and byteOffset non-negative integers, and ``byteOffset + stride ×
    (count − 1) + element size`` within its buffer view (itself within its buffer)."""
    accessor = document.objects("accessors")[index]
    where = f"accessors[{index}]"
    component = accessor.get("componentType")
    dtype = component_dtype(component)
    if dtype is None:
        known = ", ".join(str(c) for c in COMPONENT_DTYPES)
        raise InputError(
            f"componentType is {json_shown(component)}, not one of glTF's ({known})", where=where
        )
    kind = accessor.get("type")
    width = TYPE_WIDTHS.get(kind) if isinstance(kind, str) else None
    if width is None:
        raise InputError(
            f"type is {json_shown(kind)}, not one of glTF's ({', '.join(TYPE_WIDTHS)})", where=where
        )
    count = accessor.get("count")
    if isinstance(count, bool) or not isinstance(count, int):
        raise InputError(f"count is {json_shown(count)}, not an integer", where=where)
    if count < 0:
        raise InputError(f"count is {count}; a count cannot be negative", where=where)
    offset = _non_negative(accessor.get("byteOffset", 0), "byteOffset", where)
    element = _element_bytes(kind, dtype)
    view_index = accessor.get("bufferView")
    if view_index is None:
        return AccessorLayout(dtype, width, count, element, None, 0, element)
    data, view_offset, view_length, view_stride = _view(
        document, view_index, "bufferView", where=where
    )
    if view_stride and view_stride < element:
        raise InputError(
            f"its buffer view's byteStride {view_stride} is shorter than its {element}-byte "
            "elements",
            where=where,
        )
    stride = view_stride or element
    end = offset + stride * (count - 1) + element if count else offset
    if end > view_length:
        raise InputError(
            f"count {count} × stride {stride} from byteOffset {offset} reaches byte {end} of "
            f"bufferViews[{view_index}], which holds {view_length}",
            where=where,
        )
    return AccessorLayout(dtype, width, count, element, data, view_offset + offset, stride)


def component_dtype(value: Any) -> np.dtype[Any] | None:
    """The numpy type of a glTF ``componentType`` (None for anything else)."""
    if isinstance(value, bool) or not isinstance(value, int):
        return None
    return COMPONENT_DTYPES.get(value)


def _element_bytes(kind: str, dtype: np.dtype[Any]) -> int:
    """Bytes of one element: matrix columns start on 4-byte boundaries (glTF 2.0 §3.6.2.4),
    so a MAT2 of bytes and a MAT3 of bytes or shorts carry padding."""
    size = dtype.itemsize
    if kind == "MAT2" and size == 1:
        return 8
    if kind == "MAT3" and size < 4:
        return 3 * (-(-3 * size // 4) * 4)
    return TYPE_WIDTHS[kind] * size


def read_accessor(document: GltfDocument, index: Any, what: str = "") -> NDArray[Any]:
    """Accessor ``index`` as a ``(count, width)`` array of its component type (normalised
    integers as floats in [0, 1] or [−1, 1]), sparse substitution applied; every offset and
    length checked against its buffer view and buffer (see :func:`accessor_layout`).
    ``what`` names the reference for an index out of range (``its input``)."""
    accessors = document.objects("accessors")
    index = index_in(index, len(accessors), what or "an accessor index")
    layout = accessor_layout(document, index)
    where = f"accessors[{index}]"
    accessor = accessors[index]
    if layout.element != layout.width * layout.dtype.itemsize:
        raise InputError(
            f"a {accessor['type']} of {8 * layout.dtype.itemsize}-bit components is not read",
            where=where,
        )
    rows = layout.rows().copy()
    sparse = accessor.get("sparse")
    if sparse is not None:
        where_at, values = sparse_parts(document, layout, sparse, where)
        rows[where_at] = values
    if accessor.get("normalized") is True and layout.dtype.kind in "iu":
        scaled = rows.astype(np.float64) / np.iinfo(layout.dtype).max
        return np.maximum(scaled, -1.0)
    return rows


def _non_negative(value: Any, name: str, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise InputError(f"{name} is {json_shown(value)}, not a non-negative integer", where=where)
    return value


def check_view(view: dict[str, Any], index: int, buffers: list[bytes]) -> tuple[int, int, int, int]:
    """A buffer view's buffer, offset, length and stride (0 when tightly packed), checked:
    the stride 4 to 252 bytes, the view within its buffer."""
    where = f"bufferViews[{index}]"
    buffer = index_in(view.get("buffer"), len(buffers), "buffer", where=where)
    offset = _non_negative(view.get("byteOffset", 0), "byteOffset", where)
    length = _non_negative(view.get("byteLength"), "byteLength", where)
    stride = view.get("byteStride")
    if stride is not None:
        stride = _non_negative(stride, "byteStride", where)
        if not 4 <= stride <= 252:
            raise InputError(f"byteStride is {stride}; glTF allows 4 to 252", where=where)
    if offset + length > len(buffers[buffer]):
        raise InputError(
            f"byteOffset {offset} + byteLength {length} reaches past the end of "
            f"buffers[{buffer}] ({len(buffers[buffer])} bytes)",
            where=where,
        )
    return buffer, offset, length, stride or 0


def _view(
    document: GltfDocument, view_index: Any, what: str, *, where: str
) -> tuple[bytes, int, int, int]:
    """The buffer, offset, length and stride of the buffer view that ``where``'s ``what``
    names."""
    views = document.objects("bufferViews")
    index = index_in(view_index, len(views), what, where=where)
    buffer, offset, length, stride = check_view(views[index], index, document.buffers)
    return document.buffers[buffer], offset, length, stride


def sparse_parts(
    document: GltfDocument, layout: AccessorLayout, sparse: Any, where: str
) -> tuple[NDArray[np.int64], NDArray[Any]]:
    """The indices ``(n,)`` and values ``(n, width)`` of an accessor's sparse substitution,
    every count, index and offset checked."""
    where = f"{where}.sparse"
    if not isinstance(sparse, dict):
        raise InputError(f"is {json_kind(sparse)}, not an object", where=where)
    n = sparse.get("count")
    if isinstance(n, bool) or not isinstance(n, int) or not 0 < n <= layout.count:
        raise InputError(
            f"count is {json_shown(n)}; it must be 1 to the accessor's count {layout.count}",
            where=where,
        )
    indices, values = sparse.get("indices"), sparse.get("values")
    for part, name in ((indices, "indices"), (values, "values")):
        if not isinstance(part, dict):
            raise InputError(f"is {json_kind(part)}, not an object", where=f"{where}.{name}")
    assert isinstance(indices, dict) and isinstance(values, dict)
    component = indices.get("componentType")
    index_type = component_dtype(component)
    if index_type is None or index_type.kind != "u":
        raise InputError(
            f"componentType is {json_shown(component)}, not 5121, 5123 or 5125",
            where=f"{where}.indices",
        )

    def read(part: dict[str, Any], dtype: np.dtype[Any], width: int, name: str) -> NDArray[Any]:
        at = f"{where}.{name}"
        data, view_offset, view_length, _ = _view(
            document, part.get("bufferView"), "bufferView", where=at
        )
        offset = _non_negative(part.get("byteOffset", 0), "byteOffset", at)
        size = n * width * dtype.itemsize
        if offset + size > view_length:
            raise InputError(
                f"{n} elements of {width * dtype.itemsize} bytes from byteOffset {offset} "
                f"reach past the end of their buffer view ({view_length} bytes)",
                where=at,
            )
        start = view_offset + offset
        return np.frombuffer(data, dtype=dtype, count=n * width, offset=start).reshape(n, width)

    where_at = read(indices, index_type, 1, "indices")[:, 0].astype(np.int64)
    if np.any(where_at >= layout.count):
        raise InputError(
            f"holds index {int(where_at.max())}, past the accessor's count {layout.count}",
            where=f"{where}.indices",
        )
    return where_at, read(values, layout.dtype, layout.width, "values")
