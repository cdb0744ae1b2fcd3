"""The split manifest: image sizes and the data set fingerprint, kept in the split's metadata folder.

Reading 28k image headers costs over a second, so a split may carry
``<split>/.ul14tools/manifest.json`` (see :mod:`ul14tools.splitmeta`) recording each image's pixel
size and byte count.  An entry is trusted only while the file on disk still has the recorded byte
count; any other image is read through OpenImageIO as usual.  Splits written before the metadata
folder existed keep ``manifest.json`` in the split folder itself; it is read there too.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from . import atomic, splitmeta

MANIFEST_NAME = splitmeta.MANIFEST
MANIFEST_FORMAT = "ul14tools-manifest/1"


class UnreadableImage(OSError):
    """An image file exists but its header cannot be read (the message names the file)."""


def read_image_size(path: Path) -> tuple[int, int]:
    """(height, width) from the image header; raises ``UnreadableImage`` (an ``OSError``)
    naming the file, ``FileNotFoundError`` when there is none."""
    import OpenImageIO as oiio  # imported here: scoring with a manifest never needs it

    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such image")
    try:
        inp = oiio.ImageInput.open(str(path))
    except (TypeError, UnicodeError):  # OpenImageIO takes UTF-8 names only
        raise UnreadableImage(f"{os.fsencode(path)!r}: name is not valid UTF-8") from None
    if inp is None:
        message = "; ".join(line.strip() for line in oiio.geterror().splitlines() if line.strip())
        raise UnreadableImage(f"{path}: cannot read image: {message or 'unknown format'}")
    try:
        spec = inp.spec()
        return int(spec.height), int(spec.width)
    finally:
        inp.close()


def find_manifest(split_root: str | Path) -> Path | None:
    """The split's manifest file: in its metadata folder, else at the legacy place, else None."""
    return splitmeta.existing(splitmeta.manifest_path(split_root))


def read_manifest(path: Path) -> dict:
    """The manifest's body; ``ValueError`` (or ``OSError``) naming the file when it is not one."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: unreadable manifest: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{path}: malformed JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise ValueError(f"{path}: not a {MANIFEST_FORMAT} manifest")
    return data


def manifest_images(data: dict) -> dict[str, tuple[int, int, int]]:
    """``{"<query>/Satellite/<view>": (height, width, bytes)}``; malformed entries left out."""
    images = data.get("images")
    if not isinstance(images, dict):
        return {}
    return {rel: tuple(entry) for rel, entry in images.items()
            if type(entry) is list and len(entry) == 3 and all(type(v) is int and v > 0 for v in entry)}


class ImageSizes:
    """Image sizes of one split, from its manifest where it is still valid, else from headers."""

    def __init__(self, split_root: Path):
        self.root = Path(split_root)
        self.cached: dict[str, tuple[int, int, int]] = {}
        self.hits = 0
        self.misses = 0
        path = find_manifest(self.root)
        if path is not None:
            try:
                self.cached = manifest_images(read_manifest(path))
            except (OSError, ValueError):
                pass  # an unreadable cache is ignored, never trusted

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
    """Write ``<split>/.ul14tools/manifest.json`` for a :class:`~ul14tools.layout.TestSplit`
    (atomically), and drop an older manifest of ours at the legacy place, which the UL14
    authors' loader would take for a query folder."""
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
    target = splitmeta.manifest_path(split.root)
    atomic.write_text(target, json.dumps(body, indent=0, sort_keys=True) + "\n")
    _drop_legacy_manifest(target)
    return target


def _drop_legacy_manifest(target: Path) -> None:
    """Remove the legacy ``<split>/manifest.json`` only if it is one of our manifests (a cache
    just rewritten at ``target``); any other file of that name is the user's and stays."""
    old = splitmeta.legacy(target)
    try:
        read_manifest(old)
    except (OSError, ValueError):
        return
    old.unlink(missing_ok=True)
