"""Cross-correlation of a UAV feature map over a satellite feature map, batched."""
from __future__ import annotations

import torch
import torch.nn.functional as F

#: From this kernel side on, the FFT is faster than a direct convolution on a CPU (measured:
#: a 32 x 32 kernel over 100 x 100 x 64 takes 176 ms direct, a few ms by FFT).
FFT_FROM = 12
_FORCE_DIRECT = False


class direct_only:
    """Within this context "auto" always convolves directly (for counting multiply-adds)."""

    def __enter__(self) -> None:
        global _FORCE_DIRECT
        self._before, _FORCE_DIRECT = _FORCE_DIRECT, True

    def __exit__(self, *exc: object) -> None:
        global _FORCE_DIRECT
        _FORCE_DIRECT = self._before


def cross_correlation(uav: torch.Tensor, sat: torch.Tensor, padding: int | None = None,
                      method: str = "auto", scale: float = 1.0) -> torch.Tensor:
    """Slide each sample's UAV map (B, C, k, k) over its own satellite map (B, C, H, W).

    ``padding`` defaults to k // 2 ("half the kernel"), giving H + 2 * (k // 2) - k + 1 rows.
    ``method``: "direct" is one grouped convolution for the whole batch (groups = B: the
    satellite maps become the B * C channels of one image, the UAV maps its B filters);
    "fft" multiplies spectra, summed over channels; "auto" picks by kernel size. Returns
    (B, 1, H', W') times ``scale``. Half-precision inputs are correlated in float32: under
    mixed precision a 32 x 32 x 64 correlation sums 65,536 products and overflows float16.

    Geometry: with padding k // 2 and an even kernel, output cell i is centred on the boundary
    between satellite cells i - 1 and i, that is on input position i * stride (see
    ``cell_position``). Both methods give the same numbers up to rounding (tests check it).
    """
    b, c, kh, kw = uav.shape
    if sat.shape[:2] != (b, c):
        raise ValueError(f"batch and channels differ: UAV {tuple(uav.shape)}, satellite {tuple(sat.shape)}")
    ph, pw = (kh // 2, kw // 2) if padding is None else (padding, padding)
    low = (torch.float16, torch.bfloat16)
    with torch.autocast(device_type=sat.device.type, enabled=False):
        return _correlate(uav.float() if uav.dtype in low else uav,
                          sat.float() if sat.dtype in low else sat, ph, pw, method) * scale


def _correlate(uav: torch.Tensor, sat: torch.Tensor, ph: int, pw: int, method: str) -> torch.Tensor:
    b, c, kh, kw = uav.shape
    if method == "auto":
        method = "fft" if min(kh, kw) >= FFT_FROM and not _FORCE_DIRECT else "direct"
    if method == "direct":
        out = F.conv2d(sat.reshape(1, b * c, *sat.shape[2:]), uav, padding=(ph, pw), groups=b)
        return out.reshape(b, 1, *out.shape[2:])
    if method != "fft":
        raise ValueError(f"method must be auto, direct or fft, not {method!r}")
    padded = F.pad(sat, (pw, pw, ph, ph))
    hp, wp = padded.shape[-2:]
    spec_s = torch.fft.rfft2(padded, s=(hp, wp))
    spec_k = torch.fft.rfft2(uav, s=(hp, wp))
    full = torch.fft.irfft2((spec_s * spec_k.conj()).sum(1, keepdim=True), s=(hp, wp))
    return full[..., :hp - kh + 1, :wp - kw + 1]


def cell_position(cell: float | torch.Tensor, cells: int, size: int) -> float | torch.Tensor:
    """Input position (pixel-index convention) of cell ``cell`` of a correlation map of
    ``cells`` cells over an input of ``size`` pixels: the map's cells sit at 0, size / n, ...,
    size, with n = cells - 1 (padding k // 2 adds one cell to the n cells of the feature map)."""
    return cell * size / (cells - 1)


def nearest_cell(position: float | torch.Tensor | list[float], cells: int, size: int) -> torch.Tensor:
    """The cell of such a map nearest an input position (inverse of :func:`cell_position`)."""
    return torch.clamp(torch.round(torch.as_tensor(position, dtype=torch.float64) * (cells - 1) / size),
                       0, cells - 1).long()
