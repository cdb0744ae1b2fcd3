"""Every option of a build, as plain data (recorded in ``<split>/.ul14tools/build.json``), and
where a build keeps its own working files inside the split's metadata folder."""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

from .. import splitmeta
from ..constants import UL14_MAP_SIZES

STAGING = "partial"  # <split>/.ul14tools/partial/<i>of<N>/<query>: queries being assembled
LOCKS = "locks"  # <split>/.ul14tools/locks/: who is building which shard
LEGACY_STAGING = ".partial"  # where builds before the metadata folder assembled their queries


def shard_tag(shard: tuple[int, int]) -> str:
    return f"{shard[0]}of{shard[1]}"


def staging_root(split_dir: Path) -> Path:
    return splitmeta.meta_dir(split_dir) / STAGING


def staging_dir(split_dir: Path, shard: tuple[int, int]) -> Path:
    """One staging folder per shard: only the holder of that shard's lock writes into it."""
    return staging_root(split_dir) / shard_tag(shard)


def lock_dir(split_dir: Path) -> Path:
    return splitmeta.meta_dir(split_dir) / LOCKS


KINDS = ("train", "test")
UAV_SOURCES = ("exif", "mcap", "csv")  # EXIF GPS of SRC/uav/**.JPG, MCAP flight logs, a positions CSV
TRAIN_FORMATS = ("tif", "jpg")


@dataclass(frozen=True)
class BuildOptions:
    kind: str  # "test" or "train"
    places: tuple[str, ...]  # the places that go to this split; never a hidden default
    seed: int = 0
    map_sizes: tuple[int, ...] = UL14_MAP_SIZES  # test views, in downsampled pixels
    cover_rate: float = 0.9
    out_size: int = 400  # side of a stored test view
    downsample: int = 2  # UL14 cut its views from half-resolution orthophotos
    train_window: int = 1280  # side of a stored train window, downsampled pixels
    train_format: str = "tif"
    uav_size: int = 512  # side of the stored (centre-cropped) UAV image
    uav_source: str = "exif"  # exif, mcap or csv
    positions_csv: str | None = None
    year: int | None = None  # test: one imagery year for all; None draws one per query
    jpeg_quality: int = 95

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"kind must be 'test' or 'train', not {self.kind!r}")
        if not self.places:
            raise ValueError("name the places of this split (--places A,B or --all-places)")
        if self.uav_source not in UAV_SOURCES:
            raise ValueError(f"uav source must be exif, mcap or csv, not {self.uav_source!r}")
        if self.uav_source == "csv" and not self.positions_csv:
            raise ValueError("--uav-source csv needs --positions FILE")
        if not 0 < self.cover_rate <= 1:
            raise ValueError(f"cover rate must be in (0, 1], not {self.cover_rate}")
        if self.downsample < 1 or self.out_size < 8 or self.uav_size < 8:
            raise ValueError("downsample >= 1, out size >= 8 and UAV size >= 8 are required")
        if not self.map_sizes or min(self.map_sizes) < 8:
            raise ValueError("map sizes must be at least 8 pixels")
        if self.train_format not in TRAIN_FORMATS:
            raise ValueError("train format must be tif or jpg")

    def covers(self, place: str | None) -> bool:
        """Whether ``place`` goes to this split (None: a place that cannot be told, which any
        split may hold)."""
        return place is None or self.places == ("*",) or place in self.places

    def record(self) -> dict:
        """What must match for a resumed build to continue the same data set."""
        data = asdict(self)
        data["map_sizes"] = list(self.map_sizes)
        data["places"] = list(self.places)
        return data
