"""Per-pixel foreground probability from the plate model, the shadow model and the subject's colours.

The binary plate test (``recon.segment``) says *foreground* when a pixel's colour is more than
``color_threshold`` deviations from the plate; a subject the colour of the wall behind it is
then simply missing, and a visual hull carves it away for every camera. The probability keeps
what the colours say about such pixels, for the occupancy fusion (``recon.fusion``). Per pixel,
two likelihoods of its RGB colour ``I`` (densities per grey level³):

- background: the plate's per-pixel Gaussian (mean ``B``, deviation ``s`` from the plate frames,
  floored at ``min_std``) with a **noise scale** ``k`` estimated on the frame itself: the
  squared distances ``z² = Σ_c ((I_c − B_c) / s_c)²`` of the pixels far from the mask follow a
  chi-square with 3 degrees of freedom when the model is right, so ``k² = median(z²) / 2.366``
  (its median), kept in [1, 16] — video compression and sensor noise above the plate's own, or
  a plate that models the backdrop poorly;
  mixed 1:1 with the **shadow** model: the plate's colour dimmed, ``r B`` with ``r`` uniform in
  ``shadow_ratio``, plus a Gaussian across that line (the noise, and half of ``shadow_chroma``
  as chromaticity spread) — the noise-aware counterpart of ``recon.segment``'s shadow test;
- foreground: the **subject's colours in this frame**, a Gaussian kernel density of the confident
  pixels' colours (the binary mask eroded by 2 px: the outline mixes subject and plate), its
  bandwidth per channel by Scott's rule (``scott_bandwidth``: the colours' deviation times
  ``N^(-1/7)``, 8–16 grey levels on the dancer), evaluated on a 32³-bin histogram (8 levels) smoothed by
  that kernel; mixed 9:1 with a uniform density over the RGB cube (colours the confident pixels
  do not show). (The former hard 16³-bin histogram weighed a colour by the one bin it fell in,
  16 levels wide whatever the data; the kernel's width follows the data by a standard rule.)

``p = L_f / (L_f + L_b)`` (equal priors). A camouflaged patch over a plate of another colour is
confident foreground and teaches the histogram its colour; where the same colour lies over a
plate that shares it, both models explain the pixel and ``p`` is no longer ~0 (the plate alone
would say background). Far from the mask (outside its bounding box grown by a quarter of its
size and 16 px) the probability is not computed: it is 0 there.

**The plate check.** The probabilities are only worth fusing where the plate is a model of the
backdrop on this frame; where it is not (a video codec's smear of the moving outline, a plate
that does not model the room), every view is *confident* on false foreground near its outline
and the fusion keeps it. So each view's model is tested where that failure lives, on the band of
background pixels ``BAND_PX`` (3-10 px) off its binary mask. Each pixel's **tail probability**
under the background model is the larger of the plate's, ``P(χ²₃ > z² / k²)``, and the shadowed
plate's, ``exp(-½ |residual|² / var)`` (the 2-D Gaussian across the line ``r B``: χ²₂); where the
model is right it is uniform in [0, 1] or larger (the larger of two tails), so **at most half of
the band lies below ½**. The sign test (binomial(n, ½), one-sided 0.1%: ``CHECK_Z``) rejects the
model when the band's share below ½ exceeds ``½ + 3.09 · ½ / √n`` (``check_limit``). The median,
not a tail point: the band also holds the subject's true misses (the pixels the fusion is to
repair, unexplained by the plate, tail ~0), and a share ε of them moves the share below ½ only to
``(1 + ε) / 2`` — on an exactly calibrated plate ε up to ``3.09 / √n`` passes (3-4% of a 5 000 -
10 000 pixel band), on a plate whose deviation exceeds the frame's noise (tails near 1: our
renders, the studio) far more — while the model's 0.2% tail share is moved by ε itself. The
pixels are treated as independent; their spatial correlation makes the test stricter than its
nominal level, and a view that fails falls back to its binary mask (the exact hull), not to
something worse. On the camouflaged dancer (png) at most 2.5% of a band lies below ½, on its mp4
video 61% on average; the uu studio passes (28-37%) though its fused hull still loses to the
exact one (docs/recon.md).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import cv2
import numpy as np
from mvtrack.checks import check_array
from mvtrack.recon.config import SegmentationConfig
from scipy.ndimage import gaussian_filter
from scipy.special import gammaincc

__all__ = ["PlateCheck", "checked_probability", "foreground_probability", "noise_scale", "plate_check",
           "scott_bandwidth"]

_CHI2_3_MEDIAN = 2.366  # median of a chi-square with 3 degrees of freedom
_BINS = 32  # histogram bins per channel
_BIN_WIDTH = 256 // _BINS  # grey levels per bin
_UNIFORM_SHARE = 0.1  # of the subject's colour density: colours the confident pixels do not show
_ERODE_PX = 2
# the noise scale's cap: a plate that poorly models the backdrop (a black plate for dark cloth)
# shows as a large scale, which keeps the backdrop ambiguous instead of certain foreground
_MAX_NOISE_SCALE = 16.0
# the plate check (``plate_check``): the band of background pixels BAND_PX px off the mask, the
# share of it whose background tail probability is below 1/2 (at most 1/2 when the model is
# right), and the one-sided significance of the sign test that rejects it (z for 0.1%)
BAND_PX = (3.0, 10.0)
CHECK_Z = 3.09


def noise_scale(z2: np.ndarray, background: np.ndarray) -> float:
    """Noise scale ``k`` (>= 1, <= 16) of the plate model on a frame: ``sqrt(median(z²) / 2.366)``
    over the ``background`` pixels (every third one of them from 30 000 on); 1 when there are
    fewer than 100."""
    vals = z2[background]
    if vals.size < 100:
        return 1.0
    if vals.size >= 30_000:
        vals = vals[::3]
    med = np.partition(vals, vals.size // 2)[vals.size // 2]
    return float(np.clip(np.sqrt(med / _CHI2_3_MEDIAN), 1.0, _MAX_NOISE_SCALE))


def scott_bandwidth(colours: np.ndarray) -> np.ndarray:
    """(3,) float64 per-channel Gaussian kernel bandwidth in grey levels of a kernel density of
    the (N, 3) RGB ``colours``: Scott's rule in 3 dimensions, ``std_c · N^(-1/7)``, at least one
    histogram bin (``_BIN_WIDTH``)."""
    x = check_array(colours, "colours", shape=(None, 3))
    if len(x) < 2:
        return np.full(3, float(_BIN_WIDTH))
    return np.maximum(x.astype(np.float64).std(axis=0) * len(x) ** (-1 / 7), float(_BIN_WIDTH))


_MIN_BAND = 200  # fewer band pixels: nothing to check the plate on


def chi2_sf3(x: np.ndarray) -> np.ndarray:
    """Survival function of a chi-square with 3 degrees of freedom."""
    return gammaincc(1.5, 0.5 * np.asarray(x, dtype=np.float64))


def check_limit(n: int) -> float:
    """The largest share of ``n`` band pixels below the background model's median the sign test
    accepts: ``1/2 + CHECK_Z · (1/2) / sqrt(n)`` (binomial(n, 1/2), one-sided 0.1%)."""
    return 0.5 + CHECK_Z * 0.5 / np.sqrt(max(int(n), 1))


_PLATE_TERMS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _plate_terms(model) -> tuple[np.ndarray, np.ndarray]:
    """Per plate model, once: the Gaussian's log normaliser ``Σ log s + 1.5 log 2π`` and the mean
    deviation over the channels, (H, W) float32 each."""
    if model not in _PLATE_TERMS:
        _PLATE_TERMS[model] = ((np.log(model.std).sum(axis=2) + 1.5 * np.log(2 * np.pi)).astype(np.float32),
                               model.std.mean(axis=2).astype(np.float32))
    return _PLATE_TERMS[model]


def _crop(mask: np.ndarray) -> tuple[slice, slice] | None:
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return None
    H, W = mask.shape
    gr = (rows[-1] - rows[0]) // 4 + 16
    gc = (cols[-1] - cols[0]) // 4 + 16
    return (slice(max(rows[0] - gr, 0), min(rows[-1] + gr + 1, H)),
            slice(max(cols[0] - gc, 0), min(cols[-1] + gc + 1, W)))


@dataclass(frozen=True)
class PlateCheck:
    """The plate check of one view and frame (``plate_check``, module doc).

    ``share``: the band's share of pixels below the background model's median (tail probability
    < 1/2); ``limit``: the most the sign test accepts (``check_limit``); ``pixels``: the band's
    size; ``noise_scale``: the frame's ``k``; ``trusted``: ``share <= limit``. ``exceedance``
    (reported, not tested): the band's share below tail probability 0.002, the model's 0.2%.
    """

    trusted: bool
    share: float
    limit: float
    pixels: int
    noise_scale: float
    exceedance: float

    def record(self) -> dict:
        """JSON-ready dict (the recon records' ``plate_check`` per camera)."""
        return {"trusted": bool(self.trusted), "share": round(float(self.share), 4),
                "limit": round(float(self.limit), 4), "pixels": int(self.pixels),
                "noise_scale": round(float(self.noise_scale), 3), "exceedance": round(float(self.exceedance), 4)}


def plate_check(tail: np.ndarray, band: np.ndarray, k: float = 1.0) -> PlateCheck:
    """Whether the plate model of a view holds on this frame near its mask (module doc).

    Parameters
    ----------
    tail : (H, W) float
        Each pixel's background tail probability: uniform in [0, 1] (or larger) where the
        background model is right.
    band : (H, W) bool
        The background pixels ``BAND_PX`` off the mask.
    k : float
        The frame's noise scale (reported).

    Returns
    -------
    PlateCheck
        Not trusted when the band has fewer than ``_MIN_BAND`` pixels (nothing to check on).
    """
    vals = np.asarray(tail)[np.asarray(band, dtype=bool)]
    n = int(vals.size)
    if n < _MIN_BAND:
        return PlateCheck(False, 1.0, 0.0, n, float(k), 1.0)
    share = float(np.count_nonzero(vals < 0.5)) / n
    limit = float(check_limit(n))
    return PlateCheck(bool(share <= limit), share, limit, n, float(k), float(np.count_nonzero(vals < 0.002)) / n)


def checked_probability(mask: np.ndarray, probability: np.ndarray, check: PlateCheck | None) -> np.ndarray:
    """The probability a view fuses: its own when its plate check passed (or it has none), else its
    binary ``mask`` as 0/1 (the exact hull's vote)."""
    if check is None or check.trusted:
        return probability
    return np.asarray(mask, dtype=bool).astype(np.float32)


def foreground_probability(image: np.ndarray, model, mask: np.ndarray,
                           config: SegmentationConfig, *, check: bool = False):
    """(H, W) float32 probability in [0, 1] that each pixel shows the subject (see module doc).

    Parameters
    ----------
    image : (H, W, 3) uint8
        RGB frame.
    model : recon.segment.PlateModel
        The camera's plate statistics.
    mask : (H, W) bool
        The binary silhouette of this frame (``Segmenter.mask``): its eroded pixels are the
        confident foreground the subject's colour model is learned from.
    config : SegmentationConfig
        ``shadow_ratio``, ``shadow_chroma`` (the shadow model).

    check : bool
        Also return the view's ``PlateCheck`` (``plate_check`` on the band ``BAND_PX`` off the
        mask).

    Returns
    -------
    (H, W) float32
        0 where the binary mask is empty or far from it.
    PlateCheck
        With ``check`` only.
    """
    img = check_array(image, "image", shape=model.mean.shape, dtype=np.uint8)
    m = check_array(mask, "mask", shape=img.shape[:2], dtype=bool)
    out = np.zeros(m.shape, np.float32)
    box = _crop(m)
    if box is None:
        return (out, plate_check(np.zeros(0), np.zeros(0, bool))) if check else out
    x = img[box].astype(np.float32)
    B, s = model.mean[box], model.std[box]
    log_norm, s_mean = _plate_terms(model)
    log_norm, s_mean = log_norm[box], s_mean[box]
    mk = m[box]
    z2 = np.einsum("hwc,hwc->hw", (x - B) / s, (x - B) / s)
    # the noise scale from the pixels of the crop away from the subject (3 px off the mask)
    near = cv2.dilate(mk.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    k = noise_scale(z2, ~near)
    log_b = -0.5 * z2 / k**2 - log_norm - 3.0 * np.log(k)
    # cast shadow: the plate's colour dimmed by r in shadow_ratio (uniform), plus the noise and a
    # chromaticity spread of half shadow_chroma across the line r B: the 2-D Gaussian of the
    # residual off the line times the density 1 / ((hi - lo) |B|) along it
    bb = np.einsum("hwc,hwc->hw", B, B) + 1e-6
    norm = np.sqrt(bb)
    lo, hi = config.shadow_ratio
    ratio = np.clip(np.einsum("hwc,hwc->hw", x, B) / bb, lo, hi)
    res = x - ratio[..., None] * B
    var = (k * s_mean) ** 2 + (0.5 * config.shadow_chroma * ratio * norm) ** 2
    log_sh = (-0.5 * np.einsum("hwc,hwc->hw", res, res) / var - np.log(2 * np.pi * var)
              - np.log((hi - lo) * norm))
    log_b = np.logaddexp(log_b, log_sh) - np.log(2.0)  # plate or shadowed plate, equal odds
    # the subject's colours in this frame
    core = cv2.erode(mk.astype(np.uint8), np.ones((2 * _ERODE_PX + 1,) * 2, np.uint8)) > 0
    if not core.any():
        core = mk
    idx = (img[box] // _BIN_WIDTH).astype(np.int64)
    flat = (idx[..., 0] * _BINS + idx[..., 1]) * _BINS + idx[..., 2]
    hist = np.bincount(flat[core], minlength=_BINS**3).astype(np.float64).reshape((_BINS,) * 3)
    hist = gaussian_filter(hist, scott_bandwidth(img[box][core]) / _BIN_WIDTH, mode="constant", truncate=3.0)
    density = hist.ravel() / (hist.sum() * _BIN_WIDTH**3)  # per grey level³
    log_f = np.log((1 - _UNIFORM_SHARE) * density[flat] + _UNIFORM_SHARE / 256.0**3)
    out[box] = (1.0 / (1.0 + np.exp(np.clip(log_b - log_f, -60, 60)))).astype(np.float32)
    if not check:
        return out
    # the plate check: each pixel's tail probability under the background model, the larger of
    # the plate's (z² / k², chi-square 3 dof) and the shadowed plate's (the residual off the
    # line r B over its variance, chi-square 2 dof), on the band BAND_PX off the mask
    z2k = z2 / np.float32(k * k)
    tail = np.maximum(chi2_sf3(z2k), np.exp(-0.5 * np.einsum("hwc,hwc->hw", res, res) / var))
    dist = cv2.distanceTransform((~mk).astype(np.uint8), cv2.DIST_L2, 5)
    band = (dist >= BAND_PX[0]) & (dist <= BAND_PX[1])
    return out, plate_check(tail, band, k)
