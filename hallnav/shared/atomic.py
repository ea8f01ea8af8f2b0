"""Write files so that a reader never sees half of one: temp name, fsync, rename.

Every file hallnav writes goes through here: ``write_bytes``/``write_text``/
``write_json``/``write_image`` for data in memory, and ``target(path)`` for a
library that wants a file name of its own (``torch.save``, ``onnx.save``,
``np.save``): it yields a temporary path in the same folder, then fsyncs and
renames it over ``path``, or removes it if the block raised. Files get the
usual permissions (0666 less the umask), not the 0600 of a temporary file.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def target(path: str | Path, suffix: str = "") -> Iterator[Path]:
    """A temporary file beside ``path`` to write to; on success it replaces ``path``.

    ``suffix`` is kept at the end of the temporary name for writers that go by it (".png", ".npy").
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".partial{suffix}", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (same-directory temp file + rename)."""
    with target(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    return write_bytes(path, text.encode())


def write_json(path: str | Path, data: Any, indent: int | None = 1) -> Path:
    return write_text(path, json.dumps(data, indent=indent) + "\n")


def write_image(path: str | Path, image_bgr) -> Path:
    """Encode a BGR image by the path's suffix (.png, .jpg) and write it atomically."""
    import cv2

    path = Path(path)
    ok, buf = cv2.imencode(path.suffix or ".png", image_bgr)
    if not ok:
        raise ValueError(f"{path}: cannot encode an image as {path.suffix!r} (use .png or .jpg)")
    return write_bytes(path, buf.tobytes())
