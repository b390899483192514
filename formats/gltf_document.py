"""The glTF 2.0 data layer: a ``.gltf``/``.glb`` file as its JSON document (plain ``dict``s,
the spec's own model) with its buffers resolved, and accessors read as numpy views.

Reading is proportional to what is used: ``json.loads`` of the JSON chunk (a few ms for a
real rig, where a dataclass decoder takes hundreds) and accessors decoded only when asked.

Resources are untrusted (DESIGN.md "Readers validate before they trust"): a buffer or image
URI is either a ``data:`` URI or a relative reference to a regular file inside the asset's
own folder — no absolute path, no scheme (``file:``, ``http:``), no ``..`` or symlink that
leaves the folder, no device or FIFO — and no resource larger than
:data:`MAX_RESOURCE_BYTES`. Anything else is an :class:`InputError` naming the URI.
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

#: The largest buffer or image sketchanim reads (bytes); glTF's own limit is 2³² − 1.
MAX_RESOURCE_BYTES = 1 << 30
GLB_MAGIC = b"glTF"
GLB_JSON = b"JSON"
GLB_BIN = b"BIN\x00"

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


def objects_of(document: dict[str, Any], key: str) -> list[dict[str, Any]]:
    value = document.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise InputError(f"'{key}' must be an array of objects")
    return value


def index_in(value: Any, count: int, what: str) -> int:
    """``value`` as an index into an array of ``count`` elements, or an InputError."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < count:
        raise InputError(f"{what} is {value!r}, which names nothing (there are {count})")
    return value


# parsing ----------------------------------------------------------------------------------


def parse_gltf(data: bytes, *, folder: Path | None = None) -> GltfDocument:
    """A :class:`GltfDocument` from the bytes of a ``.gltf`` or ``.glb`` file, its external
    resources read from ``folder`` under the rules of the module docstring."""
    document, bin_chunk = _split_container(data)
    version = (
        document.get("asset", {}).get("version")
        if isinstance(document.get("asset"), dict)
        else None
    )
    if isinstance(version, str) and not version.startswith("2"):
        raise InputError(f"is glTF {version}; sketchanim reads glTF 2.0")
    files: list[str] = []
    buffers = _read_buffers(document, bin_chunk, folder, files)
    for i, view in enumerate(objects_of(document, "bufferViews")):
        _check_view(view, i, buffers)
    images: dict[int, bytes] = {}
    for i, image in enumerate(objects_of(document, "images")):
        uri = image.get("uri")
        if uri is None:
            continue
        if not isinstance(uri, str):
            raise InputError(f"image {i} has a uri that is not a string")
        if not uri.startswith("data:"):
            images[i] = read_resource(uri, folder, f"image {i}", files)
    return GltfDocument(document, buffers, images, folder, files)


def _split_container(data: bytes) -> tuple[dict[str, Any], bytes | None]:
    """The JSON document and the GLB binary chunk (None for a ``.gltf``)."""
    bin_chunk = None
    if data[:4] == GLB_MAGIC:
        if len(data) < 12:
            raise InputError("is not a valid GLB file: truncated header")
        _, version, total = struct.unpack_from("<4sII", data, 0)
        if version != 2:
            raise InputError(f"is a GLB file of version {version}; sketchanim reads version 2")
        if total > len(data):
            raise InputError(f"is a truncated GLB file ({len(data)} of {total} bytes)")
        chunks: list[tuple[bytes, bytes]] = []
        offset = 12
        while offset + 8 <= total:
            length, kind = struct.unpack_from("<I4s", data, offset)
            start, end = offset + 8, offset + 8 + length
            if end > total:
                raise InputError(f"is a truncated GLB file: its {kind!r} chunk runs past the end")
            chunks.append((kind, data[start:end]))
            offset = end
        if not chunks or chunks[0][0] != GLB_JSON:
            raise InputError("is not a valid GLB file: its first chunk is not JSON")
        text = chunks[0][1]
        bin_chunk = next((c for k, c in chunks[1:] if k == GLB_BIN), None)
    else:
        text = data
    try:
        document = json.loads(text.decode("utf-8-sig"))
    except UnicodeDecodeError as err:
        raise InputError(f"is not a valid glTF file: not UTF-8 ({err.reason})") from None
    except json.JSONDecodeError as err:
        raise InputError(f"is not a valid glTF file: {err}") from None
    except RecursionError:
        raise InputError("is not a valid glTF file: its JSON nests too deeply") from None
    if not isinstance(document, dict):
        raise InputError("is not a valid glTF file: its JSON is not an object")
    return document, bin_chunk


def _read_buffers(
    document: dict[str, Any], bin_chunk: bytes | None, folder: Path | None, files: list[str]
) -> list[bytes]:
    out = []
    for i, buffer in enumerate(objects_of(document, "buffers")):
        what = f"buffer {i}"
        length = buffer.get("byteLength")
        if isinstance(length, bool) or not isinstance(length, int) or length < 0:
            raise InputError(f"{what} has no valid byteLength")
        if length > MAX_RESOURCE_BYTES:
            raise InputError(f"{what} declares {length} bytes, over the limit")
        uri = buffer.get("uri")
        if uri is None:
            if i != 0 or bin_chunk is None:
                raise InputError(f"{what} has no uri and is not the GLB binary chunk")
            raw = bin_chunk
        elif not isinstance(uri, str):
            raise InputError(f"{what} has a uri that is not a string")
        elif uri.startswith("data:"):
            raw = decode_data_uri(uri, what)
        else:
            raw = read_resource(uri, folder, what, files)
        if len(raw) < length:
            raise InputError(f"{what} holds {len(raw)} bytes, fewer than its byteLength {length}")
        out.append(raw)
    return out


def decode_data_uri(uri: str, what: str) -> bytes:
    """The bytes of a base64 ``data:`` URI."""
    header, comma, payload = uri.partition(",")
    if not comma or not header.endswith(";base64"):
        raise InputError(f"{what} has a data URI that is not base64")
    if len(payload) // 4 * 3 > MAX_RESOURCE_BYTES:
        raise InputError(f"{what} has a data URI over the size limit")
    try:
        return base64.b64decode(payload, validate=True)
    except (binascii.Error, ValueError):
        raise InputError(f"{what} has a malformed base64 data URI") from None


def read_resource(uri: str, folder: Path | None, what: str, files: list[str]) -> bytes:
    """The bytes of the file a relative ``uri`` names inside ``folder``, under the rules of
    the module docstring; its resolved path is appended to ``files``."""
    shown = uri if len(uri) <= 80 else uri[:77] + "..."
    scheme = _SCHEME.match(uri)
    if scheme:
        raise InputError(
            f"{what} URI {shown!r} uses the '{scheme.group(1)}:' scheme; sketchanim reads "
            "only data: URIs and files inside the asset's folder"
        )
    relative = urllib.parse.unquote(uri)
    if "\x00" in relative or relative.startswith(("/", "\\")):
        raise InputError(
            f"{what} URI {shown!r} is an absolute path; sketchanim reads only files inside "
            "the asset's folder"
        )
    if folder is None:
        raise InputError(f"{what} URI {shown!r} names a file, but the asset was read from memory")
    root = Path(os.path.realpath(folder))
    target = Path(os.path.realpath(root / relative))
    if target != root and root not in target.parents:
        raise InputError(f"{what} URI {shown!r} points outside the asset's folder")
    try:
        # Non-blocking, so a FIFO planted in the folder cannot hang the open.
        fd = os.open(target, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise InputError(f"{what} URI {shown!r}: no such file") from None
    except OSError as err:
        raise InputError(f"{what} URI {shown!r}: cannot read: {err.strerror}") from None
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        raise InputError(f"{what} URI {shown!r} is not a regular file")
    if info.st_size > MAX_RESOURCE_BYTES:
        os.close(fd)
        raise InputError(f"{what} URI {shown!r} is {info.st_size} bytes, over the limit")
    with os.fdopen(fd, "rb") as handle:
        data = handle.read(info.st_size)
    files.append(str(target))
    return data


# accessors --------------------------------------------------------------------------------


def read_accessor(document: GltfDocument, index: Any, what: str = "") -> NDArray[Any]:
    """Accessor ``index`` as a ``(count, width)`` array of its component type (normalised
    integers as floats in [0, 1] or [−1, 1]), sparse substitution applied; every offset and
    length checked against its buffer view and buffer."""
    accessors = document.objects("accessors")
    index = index_in(index, len(accessors), what or "an accessor index")
    accessor = accessors[index]
    label = f"accessor {index}"
    dtype = COMPONENT_DTYPES.get(accessor.get("componentType"))  # type: ignore[arg-type]
    if dtype is None:
        raise InputError(f"{label} has an unknown componentType {accessor.get('componentType')!r}")
    width = TYPE_WIDTHS.get(accessor.get("type"))  # type: ignore[arg-type]
    if width is None:
        raise InputError(f"{label} has an unknown type {accessor.get('type')!r}")
    if accessor.get("type") in ("MAT2", "MAT3") and dtype.itemsize < 4:
        raise InputError(f"{label}: {accessor['type']} of 8- or 16-bit components is not read")
    count = accessor.get("count")
    if isinstance(count, bool) or not isinstance(count, int) or count < 0:
        raise InputError(f"{label} has no valid count")
    offset = _non_negative(accessor.get("byteOffset", 0), f"{label} byteOffset")
    view_index = accessor.get("bufferView")
    if view_index is None:
        rows = np.zeros((count, width), dtype=dtype)
    else:
        data, view_offset, view_length, stride = _view(document, view_index, label)
        element = dtype.itemsize * width
        stride = stride or element
        if stride < element:
            raise InputError(f"{label}: its buffer view's byteStride is shorter than an element")
        if count and offset + stride * (count - 1) + element > view_length:
            raise InputError(f"{label} reaches past the end of its buffer view")
        if count * element > MAX_RESOURCE_BYTES:
            raise InputError(f"{label} is over the size limit")
        rows = np.ndarray(
            shape=(count, width),
            dtype=dtype,
            buffer=data,
            offset=view_offset + offset,
            strides=(stride, dtype.itemsize),
        ).copy()
    sparse = accessor.get("sparse")
    if sparse is not None:
        rows = _apply_sparse(document, rows, sparse, label)
    if accessor.get("normalized") and dtype.kind in "iu":
        scaled = rows.astype(np.float64) / np.iinfo(dtype).max
        return np.maximum(scaled, -1.0)
    return rows


def _non_negative(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise InputError(f"{what} must be a non-negative integer")
    return value


def _check_view(
    view: dict[str, Any], index: int, buffers: list[bytes]
) -> tuple[int, int, int, int]:
    """A buffer view's buffer, offset, length and stride, checked against its buffer."""
    buffer = index_in(view.get("buffer"), len(buffers), f"buffer view {index}'s buffer")
    offset = _non_negative(view.get("byteOffset", 0), f"buffer view {index} byteOffset")
    length = _non_negative(view.get("byteLength"), f"buffer view {index} byteLength")
    stride = _non_negative(view.get("byteStride", 0), f"buffer view {index} byteStride")
    if offset + length > len(buffers[buffer]):
        raise InputError(f"buffer view {index} reaches past the end of buffer {buffer}")
    return buffer, offset, length, stride


def _view(document: GltfDocument, view_index: Any, label: str) -> tuple[bytes, int, int, int]:
    """The buffer, offset, length and stride of a buffer view."""
    views = document.objects("bufferViews")
    index = index_in(view_index, len(views), f"{label}'s bufferView")
    buffer, offset, length, stride = _check_view(views[index], index, document.buffers)
    return document.buffers[buffer], offset, length, stride


def _apply_sparse(
    document: GltfDocument, rows: NDArray[Any], sparse: Any, label: str
) -> NDArray[Any]:
    if not isinstance(sparse, dict):
        raise InputError(f"{label} has a malformed sparse object")
    n = sparse.get("count")
    if isinstance(n, bool) or not isinstance(n, int) or not 0 < n <= len(rows):
        raise InputError(f"{label} has a sparse count out of range")
    indices, values = sparse.get("indices"), sparse.get("values")
    if not isinstance(indices, dict) or not isinstance(values, dict):
        raise InputError(f"{label} has malformed sparse indices or values")
    index_type = COMPONENT_DTYPES.get(indices.get("componentType"))  # type: ignore[arg-type]
    if index_type is None or index_type.kind != "u":
        raise InputError(f"{label} has sparse indices of an invalid componentType")

    def read(part: dict[str, Any], dtype: np.dtype[Any], width: int, name: str) -> NDArray[Any]:
        data, view_offset, view_length, _ = _view(document, part.get("bufferView"), label)
        offset = _non_negative(part.get("byteOffset", 0), f"{label} sparse {name} byteOffset")
        size = n * width * dtype.itemsize
        if offset + size > view_length:
            raise InputError(f"{label}: its sparse {name} reach past their buffer view")
        start = view_offset + offset
        return np.frombuffer(data[start : start + size], dtype=dtype).reshape(n, width)

    where = read(indices, index_type, 1, "indices")[:, 0].astype(np.int64)
    if np.any(where >= len(rows)):
        raise InputError(f"{label} has a sparse index past its count")
    out = rows.copy()
    out[where] = read(values, rows.dtype, rows.shape[1], "values")
    return out
