"""The split manifest: image sizes and the data set fingerprint, stored beside the query folders.

Reading 28k image headers costs over a second, so a split may carry ``manifest.json`` recording
each image's pixel size and byte count.  An entry is trusted only while the file on disk still
has the recorded byte count; any other image is read through OpenImageIO as usual.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from . import atomic

MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT = "ul14tools-manifest/1"


def read_image_size(path: Path) -> tuple[int, int]:
    """(height, width) from the image header; raises ``OSError`` naming the file."""
    import OpenImageIO as oiio  # imported here: scoring with a manifest never needs it

    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such image")
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise OSError(f"{path}: cannot read image: {oiio.geterror() or 'unknown format'}")
    try:
        spec = inp.spec()
        return int(spec.height), int(spec.width)
    finally:
        inp.close()


class ImageSizes:
    """Image sizes of one split, from its manifest where it is still valid, else from headers."""

    def __init__(self, split_root: Path):
        self.root = Path(split_root)
        self.cached: dict[str, tuple[int, int, int]] = {}
        self.hits = 0
        self.misses = 0
        path = self.root / MANIFEST_NAME
        if path.is_file():
            try:
                data = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                return  # an unreadable cache is ignored, never trusted
            images = data.get("images") if isinstance(data, dict) \
                and data.get("format") == MANIFEST_FORMAT else None
            if isinstance(images, dict):
                for rel, entry in images.items():
                    if type(entry) is list and len(entry) == 3 \
                            and all(type(v) is int and v > 0 for v in entry):
                        self.cached[rel] = tuple(entry)  # malformed entries are never trusted

    def size(self, folder: str | Path, rel_in_folder: str) -> tuple[int, int]:
        """Size of ``folder / rel_in_folder`` (folder: a query folder of this split).

        Raises ``FileNotFoundError`` when the image is missing, ``OSError`` when unreadable."""
        path = os.path.join(folder, rel_in_folder)
        st = os.stat(path)  # FileNotFoundError propagates
        entry = self.cached.get(f"{os.path.basename(folder)}/{rel_in_folder}")
        if entry is not None and st.st_size == entry[2]:
            self.hits += 1
            return entry[0], entry[1]
        self.misses += 1
        return read_image_size(Path(path))


def write_manifest(split) -> Path:
    """Write ``manifest.json`` for a :class:`~ul14tools.layout.TestSplit` (atomically)."""
    images = {}
    for query in split.queries:
        for view in query.views:
            rel = view.path.relative_to(split.root).as_posix()
            images[rel] = [view.height, view.width, os.stat(view.path).st_size]
    body = {
        "format": MANIFEST_FORMAT,
        "fingerprint": split.fingerprint(),
        "queries": len(split.queries),
        "views": split.n_views,
        "images": images,
    }
    target = split.root / MANIFEST_NAME
    atomic.write_text(target, json.dumps(body, indent=0, sort_keys=True) + "\n")
    return target
