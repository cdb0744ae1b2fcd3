"""matplotlib, set up once for every picture we write: the Agg back end (no screen needed),
and a font list that falls back glyph by glyph (matplotlib >= 3.6) to a CJK font where one is
installed, so that Chinese place and method names are drawn instead of empty boxes."""
from __future__ import annotations

import contextlib
import functools
from typing import Iterator

#: tried in order for every glyph; DejaVu Sans ships with matplotlib, the others are the CJK
#: fonts of common Linux, macOS and Windows installs (Debian: fonts-noto-cjk, fonts-wqy-microhei)
FONTS = ("DejaVu Sans", "Noto Sans CJK SC", "Noto Sans CJK JP", "Source Han Sans SC", "WenQuanYi Micro Hei",
         "WenQuanYi Zen Hei", "Droid Sans Fallback", "PingFang SC", "Hiragino Sans GB", "Microsoft YaHei",
         "SimHei")


@functools.lru_cache(maxsize=1)
def installed_fonts() -> tuple[str, ...]:
    """The names of :data:`FONTS` that matplotlib finds on this machine, in order."""
    from matplotlib import font_manager

    have = {f.name for f in font_manager.fontManager.ttflist}
    return tuple(name for name in FONTS if name in have)


def pyplot():
    """``matplotlib.pyplot`` on the Agg back end."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@contextlib.contextmanager
def style(extra: dict | None = None) -> Iterator:
    """``pyplot`` inside an rc context with the fallback fonts (and ``extra`` settings)."""
    plt = pyplot()
    with plt.rc_context({"font.family": list(installed_fonts()) or ["DejaVu Sans"], **(extra or {})}):
        yield plt
