"""Pictures draw every name they are given: CJK place and method names fall back to a CJK font
where one is installed (CI installs Debian's fonts-wqy-microhei), and every module that draws
goes through ``ul14tools.plotting``."""
import os
import re
import warnings
from pathlib import Path

import pytest

from ul14tools.plotting import installed_fonts, style

PACKAGE = Path(__file__).resolve().parents[1] / "ul14tools"
NAME = "西北工业大学 WAMF-FPI"  # a UL14 place, as its authors write it, and a method


def _missing_glyph_warnings(rc: dict | None = None) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with style(rc) as plt:
            fig, ax = plt.subplots(figsize=(3, 1))
            ax.set_title(NAME)
            fig.canvas.draw()
            plt.close(fig)
    return [str(w.message) for w in caught if "missing from" in str(w.message)]


@pytest.fixture
def cjk_font():
    fonts = [f for f in installed_fonts() if f != "DejaVu Sans"]
    if not fonts:
        assert not os.environ.get("CI"), "CI installs fonts-wqy-microhei (.ci/run)"
        pytest.skip("no CJK font installed here")
    return fonts[0]


def test_cjk_names_are_drawn_with_the_installed_cjk_font(cjk_font):
    assert _missing_glyph_warnings() == []


def test_without_the_fallback_the_same_name_loses_its_glyphs(cjk_font):
    # what every picture did before: DejaVu Sans alone draws boxes for the CJK characters
    assert _missing_glyph_warnings({"font.family": ["DejaVu Sans"]})


def test_every_module_that_draws_sets_matplotlib_up_through_plotting():
    offenders = [str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py") if p.name != "plotting.py"
                 and re.search(r"matplotlib\.use\(|import matplotlib\.pyplot|from matplotlib import pyplot",
                               p.read_text(encoding="utf-8"))]
    assert offenders == []
