"""Our splits load in the UL14 authors' own way (see ../shared/reference/UL14-FACTS.md).

Their test loader (``SiamUAV_test``) lists a split with ``glob(<split>/*)``, takes every entry for
a query folder and opens its ``labels.json`` and ``GPS_info.json``, then reads ``UAV/0.JPG`` and
every ``Satellite/*``; their train loader globs the split the same way and reads ``UAV/0.JPG``
and the ``Satellite/*.tif`` windows of each entry. The loaders below do the same steps with our
own code; a file in the split folder (our metadata used to live there) makes them crash.
"""
import glob
import json
import os

import cv2
import pytest

from ul14tools.builder import BuildOptions, build_split

VIEW_FIELDS = ("tl_E", "tl_N", "br_E", "br_N", "center_distribute_X", "center_distribute_Y", "map_size")


def _decoded(path: str):
    image = cv2.imread(path, cv2.IMREAD_COLOR)
    assert image is not None, f"{path} does not decode"
    return image


def load_like_the_authors_test_loader(split: str) -> list[dict]:
    """One item per (query, satellite view), as their test loader lists them."""
    items = []
    for entry in glob.glob(os.path.join(split, "*")):
        with open(os.path.join(entry, "labels.json"), encoding="utf8") as f:
            labels = json.load(f)
        with open(os.path.join(entry, "GPS_info.json"), encoding="utf8") as f:
            gps = json.load(f)
        uav = _decoded(os.path.join(entry, "UAV", "0.JPG"))
        for satellite in glob.glob(os.path.join(entry, "Satellite", "*")):
            name = os.path.basename(satellite)
            row, col = labels[name]
            info = gps["Satellite"][name]
            image = _decoded(satellite)
            assert 0 <= row < image.shape[0] and 0 <= col < image.shape[1]
            items.append({"uav": uav.shape, "uav_gps": (gps["UAV"]["E"], gps["UAV"]["N"]),
                          "position": (row, col), "info": [info[k] for k in VIEW_FIELDS]})
    return items


def load_like_the_authors_train_loader(split: str) -> list[tuple]:
    """One item per query: its UAV image and every satellite window."""
    items = []
    for entry in glob.glob(os.path.join(split, "*")):
        uav = _decoded(os.path.join(entry, "UAV", "0.JPG"))
        windows = glob.glob(os.path.join(entry, "Satellite", "*.tif"))
        assert windows, f"{entry}: no satellite window"
        items.append((uav.shape, [_decoded(w).shape for w in windows]))
    return items


def _opts(kind, **kw):
    return BuildOptions(kind=kind, seed=3, map_sizes=(100, 160, 240), out_size=64, train_window=96, **kw)


def test_the_authors_test_loader_reads_a_built_test_split(tiny_sources, tmp_path):
    src, info = tiny_sources
    result = build_split(src, tmp_path, _opts("test", places=("*",)), show_progress=False)
    assert result.complete
    items = load_like_the_authors_test_loader(str(tmp_path / "test"))
    assert len(items) == len(info["uav"]) * 3 == result.views


def test_the_authors_test_loader_reads_a_sharded_and_resumed_split(tiny_sources, tmp_path):
    src, info = tiny_sources
    for shard in ((2, 2), (1, 2)):
        build_split(src, tmp_path, _opts("test", places=("*",)), shard=shard, show_progress=False)
    assert len(load_like_the_authors_test_loader(str(tmp_path / "test"))) == len(info["uav"]) * 3


def test_the_authors_train_loader_reads_a_built_train_split(tiny_sources, tmp_path):
    src, _ = tiny_sources
    result = build_split(src, tmp_path, _opts("train", places=("Alpha",)), show_progress=False)
    items = load_like_the_authors_train_loader(str(tmp_path / "train"))
    assert len(items) == result.on_disk == 4
    assert all(uav == (512, 512, 3) and windows == [(96, 96, 3)] * 2 for uav, windows in items)


def test_the_loader_crashes_on_a_file_in_the_split_folder(tiny_sources, tmp_path):
    """What the loaders above would have met in our old layout (build.json in the split)."""
    src, _ = tiny_sources
    build_split(src, tmp_path, _opts("test", places=("*",)), show_progress=False)
    (tmp_path / "test" / "build.json").write_text("{}")
    with pytest.raises(NotADirectoryError):
        load_like_the_authors_test_loader(str(tmp_path / "test"))
