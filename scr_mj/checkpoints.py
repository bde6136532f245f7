"""Torch files (policy weights, training checkpoints): written atomically with an integrity
hash, and read back only when every check passes, every error naming the file.

A file holds a dict of plain values and tensors (`torch.save`). `save_torch` stores in it
``content_sha256``, the SHA-256 of everything else it holds (`content_digest`: every key and
value, and each tensor's dtype, shape and bytes), and refuses to write a non-finite tensor.
With ``compress=True`` the file is xz-compressed (the shipped weights are: `xz -dc` gives the
plain torch file). `load_torch` reads either kind and refuses a file that

- is missing, empty, truncated or not a torch file;
- fails the check of its compressed stream (CRC-64) or of a member of its zip archive (CRC-32:
  a flipped byte in a file of any age);
- holds a ``content_sha256`` that is not that of its contents (a flipped byte or an edit);
- holds a NaN or infinite floating-point tensor (`check_finite`).

Files written before the hash existed have no ``content_sha256`` and get the other checks.
"""

from __future__ import annotations

import hashlib
import io
import lzma
import struct
import zipfile
from pathlib import Path

import torch

from scr_mj import atomic

#: Key of the integrity hash in a saved dict.
HASH_KEY = "content_sha256"
XZ_MAGIC = b"\xfd7zXZ\x00"
# LZMA2 with 4-byte literal alignment suits arrays of float32: 16% smaller than the default
# on trained weights; preset 6 compresses as well as 9 here with an eighth of the memory.
_XZ_FILTERS = [{"id": lzma.FILTER_LZMA2, "preset": 6, "lc": 0, "lp": 2, "pb": 2}]


def content_digest(data) -> str:
    """SHA-256 (hex) of nested dicts, lists and tuples of tensors and plain values.

    Dict entries are taken in the order of their keys, so equal contents give equal digests
    however they were built; a tensor counts by its dtype, shape and bytes (not its strides
    or device).

    Raises:
        TypeError: on a value of another type.
    """
    digest = hashlib.sha256()
    _feed(digest, data)
    return digest.hexdigest()


def _token(digest, tag: bytes, payload: bytes) -> None:
    digest.update(tag + struct.pack("<Q", len(payload)) + payload)


def _feed(digest, value) -> None:
    if isinstance(value, torch.Tensor):
        tensor = value.detach().cpu().contiguous().reshape(-1)
        _token(digest, b"T", f"{tensor.dtype}{tuple(value.shape)}".encode())
        _token(digest, b"t", tensor.view(torch.uint8).numpy().tobytes())
    elif isinstance(value, dict):
        _token(digest, b"D", str(len(value)).encode())
        for key in sorted(value, key=lambda k: (type(k).__name__, repr(k))):
            _feed(digest, key)
            _feed(digest, value[key])
    elif isinstance(value, list | tuple):
        _token(digest, b"L" if isinstance(value, list) else b"U", str(len(value)).encode())
        for item in value:
            _feed(digest, item)
    elif value is None or isinstance(value, bool | int | float):
        _token(digest, type(value).__name__.encode(), repr(value).encode())
    elif isinstance(value, str):
        _token(digest, b"S", value.encode("utf-8"))
    elif isinstance(value, bytes):
        _token(digest, b"B", value)
    else:
        raise TypeError(f"cannot hash a {type(value).__name__} (at {value!r:.40})")


def non_finite(data, prefix: str = "") -> list[tuple[str, int, int]]:
    """The floating-point tensors in `data` that hold NaN or infinity, as
    (path of keys, count of such values, size)."""
    found = []
    if isinstance(data, torch.Tensor):
        if data.is_floating_point() or data.is_complex():
            bad = int((~torch.isfinite(data.detach())).sum())
            if bad:
                found.append((prefix or "<tensor>", bad, data.numel()))
    elif isinstance(data, dict):
        for key, value in data.items():
            found += non_finite(value, f"{prefix}/{key}" if prefix else str(key))
    elif isinstance(data, list | tuple):
        for i, value in enumerate(data):
            found += non_finite(value, f"{prefix}[{i}]")
    return found


def check_finite(data, name: str) -> None:
    """Raises ValueError naming `name` and the first tensors of `data` that are not finite."""
    found = non_finite(data)
    if found:
        shown = "; ".join(f"{key}: {bad} of {size} values" for key, bad, size in found[:3])
        more = f" and {len(found) - 3} more tensors" if len(found) > 3 else ""
        raise ValueError(f"{name} holds NaN or infinite values ({shown}{more})")


def save_torch(path, data, compress: bool = False) -> None:
    """`torch.save` of `data` (a dict gets its `HASH_KEY`) into a temporary file beside
    `path`, then an atomic rename (`scr_mj.atomic`).

    Args:
        compress: xz-compress the file (slower to write; for files that are kept).

    Raises:
        ValueError: `data` holds a NaN or infinite tensor (nothing is written), or `path` is
            not a regular file.
    """
    check_finite(data, f"refusing to write {str(path)!r}: the data")
    if isinstance(data, dict):
        data = {k: v for k, v in data.items() if k != HASH_KEY}
        data[HASH_KEY] = content_digest(data)
    buffer = io.BytesIO()
    torch.save(data, buffer)
    raw = buffer.getvalue()
    atomic.write_bytes(path, compressed(raw) if compress else raw)


def compressed(raw: bytes) -> bytes:
    """A torch file's bytes xz-compressed as ``save_torch(compress=True)`` writes them
    (unchanged if they are compressed already); `load_torch` reads either."""
    if raw.startswith(XZ_MAGIC):
        return raw
    return lzma.compress(raw, format=lzma.FORMAT_XZ, filters=_XZ_FILTERS)


def load_torch(path, what: str = "checkpoint"):
    """`torch.load` (tensors and plain values only) of a file `save_torch` wrote, after
    the checks of the module docstring; the integrity hash is removed from the result.

    Args:
        what: what the file is, for the messages (e.g. ``"weights file"``).

    Raises:
        ValueError: naming `what`, the file and the check that failed.
    """
    path = Path(path)
    name = f"{what} {str(path)!r}"
    if not path.is_file():
        raise ValueError(f"{name} does not exist")
    try:
        raw = path.read_bytes()
    except OSError as error:
        raise ValueError(f"{name} cannot be read: {error.strerror}") from None
    if not raw:
        raise ValueError(f"{name} is empty")
    if raw.startswith(XZ_MAGIC):
        try:
            raw = lzma.decompress(raw, format=lzma.FORMAT_XZ)
        except (lzma.LZMAError, EOFError) as error:
            raise ValueError(f"{name} is corrupt: its xz stream fails to decompress ({error})"
                             ) from None
    buffer = io.BytesIO(raw)
    if zipfile.is_zipfile(buffer):
        try:
            broken = zipfile.ZipFile(buffer).testzip()
        except (zipfile.BadZipFile, OSError, EOFError, ValueError, RuntimeError) as error:
            raise ValueError(f"{name} is corrupt or not a torch file: {error}") from None
        if broken is not None:
            raise ValueError(f"{name} is corrupt: {broken!r} fails its CRC-32 check")
    buffer.seek(0)
    try:
        data = torch.load(buffer, map_location="cpu", weights_only=True)
    except Exception as error:  # whatever the unpickler trips on, the file is not ours
        first = str(error).splitlines()[0] if str(error).strip() else type(error).__name__
        raise ValueError(f"{name} is corrupt or not a torch file: {first}") from None
    if isinstance(data, dict) and HASH_KEY in data:
        stored = data.pop(HASH_KEY)
        try:
            actual = content_digest(data)
        except TypeError as error:
            raise ValueError(f"{name} holds data of an unexpected kind: {error}") from None
        if stored != actual:
            raise ValueError(f"{name} fails its integrity check (content SHA-256 "
                             f"{actual[:12]}..., the file says {str(stored)[:12]}...): it is "
                             "corrupt or was edited")
    check_finite(data, name)
    return data


def file_digest(path, what: str = "weights file") -> str:
    """The content SHA-256 of a torch file (`content_digest` of what `load_torch` returns):
    the same for the same weights whether or not the file is compressed or has a hash.

    Raises:
        ValueError: as `load_torch`.
    """
    return content_digest(load_torch(path, what))
