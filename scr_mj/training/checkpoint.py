"""Checkpoint files: written atomically, read with errors that name the file and the problem."""

from __future__ import annotations

import io
import pickle
import zipfile
from pathlib import Path

import torch

from scr_mj import atomic


def save_torch(path, data) -> None:
    """`torch.save` into a temporary file beside `path`, then an atomic rename."""
    buffer = io.BytesIO()
    torch.save(data, buffer)
    atomic.write_bytes(path, buffer.getvalue())


def load_torch(path):
    """`torch.load` (tensors and plain values only) with clear errors.

    Raises:
        ValueError: the file is missing, empty, truncated or not a torch file.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"checkpoint {str(path)!r} does not exist")
    if path.stat().st_size == 0:
        raise ValueError(f"checkpoint {str(path)!r} is empty")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, zipfile.BadZipFile, pickle.UnpicklingError, OSError,
            ValueError) as error:
        raise ValueError(f"checkpoint {str(path)!r} is corrupt or not a torch file: "
                         f"{str(error).splitlines()[0] if str(error) else type(error).__name__}"
                         ) from None
