"""One way to write an image through OpenImageIO: to a temporary name, renamed when whole."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from ..atomic import atomic_path


def write_image(path: Path, pixels: np.ndarray, spec: "oiio.ImageSpec", kind: str) -> None:
    """Write ``pixels`` with ``spec``; ``kind`` (e.g. "x.jpg") picks the format, since the
    temporary file's own name says nothing about it."""
    with atomic_path(path) as tmp:
        out = oiio.ImageOutput.create(kind)
        if out is None or not out.open(str(tmp), spec):
            raise OSError(f"{path}: cannot write: {oiio.geterror()}")
        ok = out.write_image(np.ascontiguousarray(pixels))
        out.close()
        if not ok:
            raise OSError(f"{path}: write failed: {oiio.geterror()}")
