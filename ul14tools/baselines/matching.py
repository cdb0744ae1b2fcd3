"""Classical matchers: where in a satellite view does the UAV photo's centre lie?

Both work on grey images and on the scale implied by the flight: the UAV photo covers
``2 * altitude * tan(fov / 2)`` metres of ground, and the view's metres per pixel follow from its
corners, so the photo's footprint in view pixels is known up to the camera's field of view.

Positions returned are (row, col) in the UL14 pixel-index convention: a pixel-centre coordinate c
of OpenCV is the position c + 0.5.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass(frozen=True)
class Prediction:
    row: float
    col: float
    score: float
    fallback: bool = False


def grey(image: np.ndarray) -> np.ndarray:
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def footprint_px(altitude_m: float, fov_deg: float, m_per_px: float) -> float:
    """Side of the UAV photo's ground footprint in view pixels."""
    return 2 * altitude_m * math.tan(math.radians(fov_deg) / 2) / m_per_px


def _template(uav: np.ndarray, side: float, angle_deg: float) -> np.ndarray | None:
    """The UAV photo resized to ``side`` px, rotated, cut to the square inscribed in the turned
    image (so that no corner falls outside the photo)."""
    n = int(round(side))
    if n < 8:
        return None
    img = cv2.resize(uav, (n, n), interpolation=cv2.INTER_AREA)
    if angle_deg % 360:
        centre = ((n - 1) / 2, (n - 1) / 2)
        img = cv2.warpAffine(img, cv2.getRotationMatrix2D(centre, angle_deg, 1.0), (n, n),
                             flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        inner = int(n / math.sqrt(2))
        off = (n - inner) // 2
        img = img[off:off + inner, off:off + inner]
    return img


@dataclass(frozen=True)
class NccMatcher:
    """Multi-scale, multi-rotation normalised cross-correlation, coarse to fine."""

    fov_deg: float = 60.0
    scales: tuple[float, ...] = (0.8, 0.9, 1.0, 1.1, 1.25)
    rotations_deg: tuple[float, ...] = tuple(range(0, 360, 30))
    coarse_template_px: int = 40

    def predict(self, uav: np.ndarray, view: np.ndarray, m_per_px: float, altitude_m: float) -> Prediction:
        uav, view = grey(uav), grey(view)
        h, w = view.shape
        side = footprint_px(altitude_m, self.fov_deg, m_per_px)
        k = min(1.0, self.coarse_template_px / side)
        coarse = cv2.GaussianBlur(cv2.resize(view, (max(int(w * k), 8), max(int(h * k), 8)),
                                             interpolation=cv2.INTER_AREA), (0, 0), 0.8)
        best = (-2.0, 0.0, 0.0, 1.0, 0.0)  # score, centre row, centre col (coarse px), scale, angle
        for scale in self.scales:
            for angle in self.rotations_deg:
                t = _template(uav, side * scale * k, angle)
                if t is None or t.shape[0] >= min(coarse.shape):
                    continue
                res = cv2.matchTemplate(coarse, cv2.GaussianBlur(t, (0, 0), 0.8), cv2.TM_CCOEFF_NORMED)
                _, score, _, (x, y) = cv2.minMaxLoc(res)
                if score > best[0]:
                    best = (score, y + t.shape[0] / 2, x + t.shape[1] / 2, scale, angle)
        score, r, c, scale, angle = best
        if score < -1:  # no template fitted: the footprint is larger than the view
            return Prediction(h / 2, w / 2, 0.0, fallback=True)
        return self._refine(uav, view, r / k, c / k, side * scale, angle, margin=2 / k + 2, score=score)

    def _refine(self, uav, view, row, col, side, angle, margin, score) -> Prediction:
        t = _template(uav, side, angle)
        h, w = view.shape
        if t is None or t.shape[0] >= min(h, w):
            return Prediction(row, col, score)
        n = t.shape[0]
        top = int(max(0, math.floor(row - n / 2 - margin)))
        left = int(max(0, math.floor(col - n / 2 - margin)))
        bottom = int(min(h, math.ceil(row + n / 2 + margin)))
        right = int(min(w, math.ceil(col + n / 2 + margin)))
        region = view[top:bottom, left:right]
        if region.shape[0] < n or region.shape[1] < n:
            return Prediction(row, col, score)
        res = cv2.matchTemplate(region, t, cv2.TM_CCOEFF_NORMED)
        _, fine, _, (x, y) = cv2.minMaxLoc(res)
        return Prediction(top + y + n / 2, left + x + n / 2, float(fine))


@dataclass
class SiftMatcher:
    """SIFT keypoints, Lowe's ratio test, RANSAC homography; the UAV photo's centre is projected
    into the view. Too few inliers (or a centre off the view) falls back to NCC."""

    ratio: float = 0.75
    min_inliers: int = 12
    ransac_px: float = 4.0
    fov_deg: float = 60.0
    fallback: NccMatcher = field(default_factory=NccMatcher)

    def __post_init__(self):
        self._sift = cv2.SIFT_create()
        self._matcher = cv2.BFMatcher(cv2.NORM_L2)
        self._cache: tuple[int, float, tuple] | None = None

    def _uav_features(self, uav: np.ndarray, target_side: float):
        """Keypoints of the UAV photo resized near the view's scale (1.5 x: detail helps); cached
        per photo and size, as the 12 views of a query share one photo."""
        n = int(np.clip(round(target_side * 1.5), 64, max(uav.shape[:2])))
        key = (id(uav), n)
        if self._cache is None or self._cache[0] != key:
            small = cv2.resize(uav, (n, n), interpolation=cv2.INTER_AREA)
            kp, desc = self._sift.detectAndCompute(small, None)
            self._cache = (key, (np.float32([p.pt for p in kp]).reshape(-1, 2), desc, n))
        return self._cache[1]

    def predict(self, uav: np.ndarray, view: np.ndarray, m_per_px: float, altitude_m: float) -> Prediction:
        g_uav, g_view = grey(uav), grey(view)
        side = footprint_px(altitude_m, self.fov_deg, m_per_px)
        pts_u, desc_u, n = self._uav_features(g_uav, side)
        kp_v, desc_v = self._sift.detectAndCompute(g_view, None)
        if desc_u is None or desc_v is None or len(desc_u) < 2 or len(desc_v) < 2:
            return self._fall_back(uav, view, m_per_px, altitude_m)
        pairs = self._matcher.knnMatch(desc_u, desc_v, k=2)
        good = [m for m, *rest in (p for p in pairs if len(p) == 2)
                if m.distance < self.ratio * rest[0].distance]
        if len(good) < self.min_inliers:
            return self._fall_back(uav, view, m_per_px, altitude_m)
        src = pts_u[[m.queryIdx for m in good]]
        dst = np.float32([kp_v[m.trainIdx].pt for m in good])
        homography, mask = cv2.findHomography(src, dst, cv2.RANSAC, self.ransac_px)
        inliers = int(mask.sum()) if mask is not None else 0
        if homography is None or inliers < self.min_inliers:
            return self._fall_back(uav, view, m_per_px, altitude_m)
        centre = np.array([(n - 1) / 2, (n - 1) / 2, 1.0])
        x, y, z = homography @ centre
        h, w = g_view.shape
        if abs(z) < 1e-9 or not (0 <= x / z < w and 0 <= y / z < h):
            return self._fall_back(uav, view, m_per_px, altitude_m)
        return Prediction(y / z + 0.5, x / z + 0.5, float(inliers))

    def _fall_back(self, uav, view, m_per_px, altitude_m) -> Prediction:
        p = self.fallback.predict(uav, view, m_per_px, altitude_m)
        return Prediction(p.row, p.col, p.score, fallback=True)
