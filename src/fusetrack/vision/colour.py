"""Hue-saturation colour model of the target's shoes (SPEC §2): histograms, distance, back-projection.

* :func:`hs_histogram` — the H-S histogram (m, m) of an image region (OpenCV HSV: H in [0, 180),
  S in [0, 256)), normalised to sum 1.
* :func:`bhattacharyya` — the Bhattacharyya distance in [0, 1]. It is
  :func:`fusetrack.tracking.association.bhattacharyya_distance` (``sqrt(1 − Σ sqrt(p̂ q̂))``), reused so
  there is one formula in the project; on normalised histograms it equals OpenCV's
  ``cv2.compareHist(..., HISTCMP_BHATTACHARYYA)`` (tested).
* :func:`reference_from_regions` — the reference histogram from example regions (their pixels pooled).
* :func:`back_project` — ``cv2.calcBackProject``: per pixel, the reference histogram's value at the
  pixel's (H, S) bin, scaled so the fullest bin is 1 (a probability-like map in [0, 1]).
* **Value bins** (:func:`colour_histogram` with ``value=True``; issue 10): hue is meaningless for dark and
  unsaturated pixels (black, white, grey shoes), where H-S says little. As in Pérez et al., "Color-based
  probabilistic tracking" (ECCV 2002), such pixels — ``S`` in the lowest saturation bin, or ``V < DARK_V`` —
  go into value bins instead, and only the others into the H-S bins. The histogram is then (m + 1, m):
  rows 0 … m−1 the paper's H-S histogram of the chromatic pixels (its saturation column 0 is empty), row m the
  value histogram of the achromatic ones (V ∈ [0, 256) in ``VALUE_BINS`` = 4 bins, the rest of the row empty).
  Every function here takes either shape; a reference of a saturated colour gives nearly the same detections in
  both (its pixels are nearly all chromatic).

Images are (H, W, 3) uint8 BGR (OpenCV's order, as :class:`fusetrack.messages.Image`). Masks are (H, W)
uint8 or bool, non-zero = inside.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fusetrack.errors import InputError
from fusetrack.tracking.association import bhattacharyya_distance, distance_to_normalised, normalised_histogram

_Result = TypeVar("_Result")

#: H and S bins each (m in SPEC §2); the same default as ``SyntheticConfig.colour_bins`` [-].
DEFAULT_BINS = 8
#: OpenCV's 8-bit HSV ranges: H in [0, 180), S in [0, 256).
H_RANGE = (0.0, 180.0)
S_RANGE = (0.0, 256.0)


def check_image(image: object, what: str = "image") -> NDArray[np.uint8]:
    """Return ``image`` as an (H, W, 3) uint8 BGR array, or raise :class:`InputError`.

    Accepts a :class:`fusetrack.messages.Image` (its ``pixels``) or an array. Empty, mono, non-uint8
    and oddly shaped arrays are refused with a one-line message.
    """
    pixels = getattr(image, "pixels", image)
    if pixels is None:
        raise InputError(f"{what}: no pixels (None)")
    arr = np.asarray(pixels)
    if arr.dtype != np.uint8:
        raise InputError(f"{what}: expected uint8 BGR pixels, got dtype {arr.dtype}")
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise InputError(f"{what}: expected shape (H, W, 3) BGR, got {arr.shape}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise InputError(f"{what}: empty image {arr.shape}")
    return np.ascontiguousarray(arr)


#: Pixels darker than this have no reliable hue or saturation (noise of a few grey levels makes S anything):
#: they are achromatic, counted by their value [0-255].
DARK_V = 64
#: Value bins of the achromatic pixels: 4 of 64 grey levels (dark = bin 0). Coarse on purpose: a shoe's value
#: spreads with its shading and the camera's exposure, its hue does not.
VALUE_BINS = 4


def has_value_bins(histogram: ArrayLike) -> bool:
    """Whether ``histogram`` is (m + 1, m): H-S plus a row of value bins (module doc); (m, m) is the paper's H-S."""
    shape = np.shape(histogram)
    return len(shape) == 2 and shape[0] == shape[1] + 1


def _check_bins(bins: int) -> int:
    if int(bins) != bins or bins < 2:
        raise InputError(f"histogram bins: need an integer >= 2, got {bins}")
    return int(bins)


def to_hsv(image: ArrayLike) -> NDArray[np.uint8]:
    """BGR (H, W, 3) uint8 → OpenCV HSV (H, W, 3) uint8 (H in [0, 180), S, V in [0, 256))."""
    import cv2

    return cv2.cvtColor(check_image(image), cv2.COLOR_BGR2HSV)


def _mask_u8(mask: ArrayLike | None, shape: tuple[int, int]) -> NDArray[np.uint8] | None:
    if mask is None:
        return None
    m = np.asarray(mask)
    if m.shape != shape:
        raise InputError(f"mask: shape {m.shape} does not match the image {shape}")
    return (m != 0).astype(np.uint8)


def hs_histogram_hsv(hsv: NDArray[np.uint8], mask: ArrayLike | None = None, bins: int = DEFAULT_BINS) -> NDArray:
    """H-S histogram (bins, bins) float64 of an HSV image (H, W, 3) uint8, optionally masked; sums to 1.

    Rows are hue bins, columns saturation bins. An empty region (mask all zero) gives all zeros, which
    is at distance 1 from everything (:func:`bhattacharyya`).
    """
    import cv2

    b = _check_bins(bins)
    m = _mask_u8(mask, hsv.shape[:2])
    hist = cv2.calcHist([hsv], [0, 1], m, [b, b], [*H_RANGE, *S_RANGE]).astype(np.float64)
    total = hist.sum()
    return hist / total if total > 0 else hist


def achromatic_hsv(hsv: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """A copy of ``hsv`` with S set to 0 where V < :data:`DARK_V` (those pixels are achromatic: value bins)."""
    import cv2

    h, s, v = cv2.split(hsv)
    _, dark = cv2.threshold(v, DARK_V - 1, 255, cv2.THRESH_BINARY_INV)  # 255 where V < DARK_V
    s = cv2.subtract(s, dark)  # dark → 255 → S saturates to 0
    return cv2.merge([h, s, v])


def colour_histogram(
    hsv: NDArray[np.uint8],
    mask: ArrayLike | None = None,
    bins: int = DEFAULT_BINS,
    value: bool = True,
    prepared: bool = False,
) -> NDArray[np.float64]:
    """Histogram of an HSV image region (sum 1): (m + 1, m) H-S plus value bins (module doc), or with
    ``value=False`` the paper's (m, m) H-S histogram. ``prepared``: ``hsv`` is already :func:`achromatic_hsv`."""
    if not value:
        return hs_histogram_hsv(hsv, mask, bins)
    import cv2

    b = _check_bins(bins)
    m = _mask_u8(mask, hsv.shape[:2])
    src = hsv if prepared else achromatic_hsv(hsv)
    h3 = cv2.calcHist([src], [0, 1, 2], m, [b, b, VALUE_BINS], [*H_RANGE, *S_RANGE, *S_RANGE])
    return _fold(h3.astype(np.float64))


def _fold(h3: NDArray[np.float64]) -> NDArray[np.float64]:
    """(m, m, VALUE_BINS) H-S-V counts → the (m + 1, m) H-S + value histogram, normalised to sum 1."""
    b = h3.shape[0]
    out = np.zeros((b + 1, b))
    out[:b, 1:] = h3[:, 1:, :].sum(axis=2)
    out[b, :VALUE_BINS] = h3[:, 0, :].sum(axis=0)
    total = out.sum()
    return out / total if total > 0 else out


def _split_tables(ref: NDArray[np.float64]) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The (m + 1, m) histogram as two ``cv2.calcBackProject`` tables: H-S (m, m) of the chromatic pixels (its
    saturation column 0 empty) and S-V (m, VALUE_BINS) of the achromatic ones (only its saturation row 0 set).
    (A 3-D numpy table would reach OpenCV as a 2-D multi-channel one, so the look-up is done as two 2-D ones;
    each pixel is in exactly one of them.)"""
    b = ref.shape[1]
    hs = ref[:b].astype(np.float32).copy()
    hs[:, 0] = 0.0
    sv = np.zeros((b, VALUE_BINS), np.float32)
    sv[0] = ref[b, :VALUE_BINS]
    return hs, sv


def hs_histogram(image: ArrayLike, mask: ArrayLike | None = None, bins: int = DEFAULT_BINS) -> NDArray[np.float64]:
    """H-S histogram (bins, bins) of a BGR image region (H, W, 3) uint8 (``mask`` (H, W) optional); sums to 1."""
    return hs_histogram_hsv(to_hsv(image), mask, bins)


def bhattacharyya(p: ArrayLike, q: ArrayLike) -> float:
    """Bhattacharyya distance in [0, 1] of two histograms of equal shape (normalised first).

    The project's one formula, :func:`fusetrack.tracking.association.bhattacharyya_distance`.
    """
    return bhattacharyya_distance(p, q)


def bhattacharyya_to(q: ArrayLike) -> Callable[[ArrayLike], float]:
    """``p ↦ bhattacharyya(p, q)`` for many histograms ``p`` against one ``q``: ``q`` normalised once, then
    :func:`fusetrack.tracking.association.distance_to_normalised` (the same numbers, tested)."""
    b = np.asarray(q, dtype=np.float64).ravel()
    qn = normalised_reference(b)

    def distance(p: ArrayLike) -> float:
        a = np.asarray(p, dtype=np.float64).ravel()
        if a.shape != b.shape:
            return bhattacharyya(a, b)  # its error, naming the shapes
        return distance_to_normalised(a, qn)

    return distance


def normalised_reference(q: ArrayLike) -> NDArray[np.float64] | None:
    """``q`` flattened (n,) float64 as :func:`bhattacharyya_to` compares with it: over its sum, negatives to 0;
    None when it sums to 0 or less (every distance then 1)."""
    return normalised_histogram(np.asarray(q, dtype=np.float64).ravel())


def reference_from_regions(
    regions: Sequence[ArrayLike],
    masks: Sequence[ArrayLike | None] | None = None,
    bins: int = DEFAULT_BINS,
    value: bool = False,
) -> NDArray[np.float64]:
    """The reference histogram, sum 1, of example BGR regions of the target's shoes: H-S (bins, bins), or with
    ``value`` H-S plus value bins (bins + 1, bins) (module doc).

    The pixels of every region (each (H_i, W_i, 3) uint8, optionally masked by ``masks[i]``) are pooled:
    each region weighs by its pixel count. Raises :class:`InputError` when there are no pixels at all.
    """
    if len(regions) == 0:
        raise InputError("reference histogram: no example regions given")
    if masks is not None and len(masks) != len(regions):
        raise InputError(f"reference histogram: {len(regions)} regions but {len(masks)} masks")
    b = _check_bins(bins)
    acc = np.zeros((b + 1, b) if value else (b, b))
    for i, region in enumerate(regions):
        img = check_image(region, f"reference region {i}")
        mask = None if masks is None else masks[i]
        m = _mask_u8(mask, img.shape[:2])
        n = img.shape[0] * img.shape[1] if m is None else int(m.sum())
        if n:
            acc += n * colour_histogram(to_hsv(img), m, b, value)
    if acc.sum() <= 0:
        raise InputError("reference histogram: the example regions have no pixels inside their masks")
    return acc / acc.sum()


def shoe_posterior(reference: ArrayLike, image_histogram: ArrayLike, prior: float) -> NDArray[np.float64]:
    """Per bin, the probability [0, 1] that a pixel of that colour is the target's shoe rather than background:
    ``π q / (π q + I)``.

    ``reference`` q and ``image_histogram`` I (same shape, each summing to 1; I, the whole image's histogram, is the
    background model: the floor, the walls, the trousers are most of any image). ``prior`` π is the odds of a shoe
    pixel against the image's own colour density. A colour only the shoes have (I ≈ its few shoe pixels) gets
    π / (π + shoe share) — over 0.5 for shoes covering less than π of the image; a colour the floor also has gets
    little (Swain and Ballard's ratio histogram, "Color indexing", IJCV 1991, in probability form). Bins neither
    has get 0.
    """
    q = np.asarray(reference, dtype=np.float64)
    q = q / q.sum()
    img = np.asarray(image_histogram, dtype=np.float64)
    num = prior * q
    den = num + img
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, num / den, 0.0)


def colour_confidence(reference: ArrayLike, posterior: ArrayLike, threshold: float, margin: float = 0.0) -> float:
    """The share [0, 1] of the target's colour distribution that this image still shows as shoe: ``Σ q g / Σ q`` over
    the reference's bins, with ``g`` each bin's grade from its :func:`shoe_posterior` p against ``threshold`` t.

    ``margin`` w [-, log-odds] = 0: ``g = 1`` where p ≥ t, else 0 (a threshold count). w > 0: a linear ramp in the
    posterior's log-odds, ``g = clip(1/2 + (logit p − logit t) / (2 w), 0, 1)``: 1/2 at the threshold, 1 from w
    above it, 0 from w below. logit p = ln(π q / I) moves with the image histogram's log ln I alone, so a frame that
    differs from another by camera noise moves each bin's g by at most |Δ ln I| / (2 w), and c by at most that
    (q-weighted): a colour at the threshold no longer turns c from 1 to 0 between frames. 1: every shoe colour is
    distinctive here; 0: the floor, the trousers or another person have them all (colour cannot tell the target)."""
    q = np.asarray(reference, dtype=np.float64)
    total = q.sum()
    if total <= 0:
        return 0.0
    p = np.asarray(posterior, dtype=np.float64)
    if margin <= 0:
        return float(q[p >= threshold].sum() / total)
    with np.errstate(divide="ignore"):
        logit = np.log(p) - np.log1p(-np.minimum(p, 1.0 - 1e-12))  # p = 0 (a bin the image lacks): -inf, g = 0
    g = np.clip(0.5 + (logit - (math.log(threshold) - math.log1p(-threshold))) / (2.0 * margin), 0.0, 1.0)
    return float((q * g).sum() / total)


def back_project(
    hsv: NDArray[np.uint8], reference: ArrayLike, scale_to_max: bool = True, prepared: bool = False
) -> NDArray[np.float32]:
    """Back-projection (H, W) float32 in [0, 1] of ``reference`` onto an HSV image (H, W, 3) uint8.

    ``reference`` (m, m) H-S: each pixel gets ``reference[h_bin, s_bin] / max(reference)``
    (``cv2.calcBackProject``): 1 for the reference's most frequent colour, 0 for colours it never has.
    (m + 1, m) H-S plus value bins: the same with achromatic pixels looked up in the value row (one
    ``calcBackProject`` of the H-S-V table). ``scale_to_max=False``: the table's values (in [0, 1]) are used
    as they are, not divided by their maximum. ``prepared``: ``hsv`` is already :func:`achromatic_hsv`.
    """
    import cv2

    ref = check_reference(reference)
    # The output has the input's depth (uint8): scale the histogram to 0-255, then back to [0, 1].
    # scale_to_max=False: ``reference`` is already a table of values in [0, 1] (e.g. weighted), used as it is.
    top = ref.max() if scale_to_max else 1.0
    scaled = (np.clip(ref / top, 0.0, 1.0) * 255.0).astype(np.float32)
    if ref.shape[0] == ref.shape[1]:
        bp = cv2.calcBackProject([hsv], [0, 1], scaled, [*H_RANGE, *S_RANGE], 1.0)
    else:
        hs, sv = _split_tables(scaled.astype(np.float64))
        achromatic = hsv if prepared else achromatic_hsv(hsv)
        bp = cv2.calcBackProject([achromatic], [0, 1], hs, [*H_RANGE, *S_RANGE], 1.0)
        bp = cv2.add(bp, cv2.calcBackProject([achromatic], [1, 2], sv, [*S_RANGE, *S_RANGE], 1.0))
    return bp.astype(np.float32) / np.float32(255.0)


# ---------------------------------------------------------------------------------------------- one frame, shared

#: The value bins' first edge is DARK_V: a pixel is dark (achromatic) exactly when it is in value bin 0, so a pixel's
#: (H bin, S bin, V bin) of its raw HSV decides where :func:`achromatic_hsv` sends it (ColourFrame relies on it).
assert DARK_V * VALUE_BINS == 256, "ColourFrame's codes need DARK_V to be the first value-bin edge"


def _code_tables(bins: int) -> tuple[NDArray[np.float32], NDArray[np.uint8], NDArray[np.int64], ...]:
    """For :class:`ColourFrame`: the (bins, bins) ``cv2.calcBackProject`` table of the H-S codes
    ``(h·m + s)·VALUE_BINS``; the (256,) look-up table of a V value's bin (OpenCV's own binning, read back from
    ``cv2.calcBackProject`` of a ramp); and per code (256,) its H, S and V bins."""
    import cv2

    hs = (np.arange(bins * bins, dtype=np.float32) * VALUE_BINS).reshape(bins, bins)
    ramp = np.arange(256, dtype=np.uint8).reshape(1, 256)
    v_bin = cv2.calcBackProject([ramp], [0], np.arange(VALUE_BINS, dtype=np.float32), [*S_RANGE], 1.0).reshape(256)
    code = np.arange(256)
    return hs, v_bin, code // (bins * VALUE_BINS), (code // VALUE_BINS) % bins, code % VALUE_BINS


_CODE_TABLES: dict[int, tuple] = {}
#: _pair_codes' tables by bins: (256, 256) uint8 the H-S code of every (H, S) pair
_PAIR_CODES: dict[int, NDArray[np.uint8]] = {}


def _pair_codes(bins: int) -> NDArray[np.uint8]:
    """(256, 256) uint8: the H-S code ``(h·m + s)·VALUE_BINS`` of every (H, S) byte pair, as ``cv2.calcBackProject``
    of :func:`_code_tables`' table writes it for a pixel of those H and S (its own binning and its 0 for an H out of
    [0, 180): read back from OpenCV, so the frame's codes are OpenCV's by construction). Made once per bins."""
    import cv2

    table = _PAIR_CODES.get(bins)
    if table is None:
        h, s = np.meshgrid(np.arange(256, dtype=np.uint8), np.arange(256, dtype=np.uint8), indexing="ij")
        pairs = np.stack([h, s, np.zeros_like(h)], axis=-1)
        table = cv2.calcBackProject([pairs], [0, 1], _CODE_TABLES[bins][0], [*H_RANGE, *S_RANGE], 1.0)
        table.flags.writeable = False
        _PAIR_CODES[bins] = table
    return table


_FOLD_INDEX: dict[tuple[int, bool], NDArray[np.int64]] = {}
#: ColourFrame._lut_u8's tables by (bins, value, scale_to_max, shape, bytes) of the table, oldest first
_LUT_CACHE: dict[tuple, NDArray[np.uint8]] = {}
#: How many entries each of the vision stage's small caches keeps (:func:`remember`)
CACHE_SIZE = 32


def remember(cache: dict, key: object, value: object, size: int = CACHE_SIZE) -> None:
    """Put ``value`` in ``cache`` under ``key``, first dropping the oldest entry when ``size`` are held (a dict keeps
    insertion order): the vision stage's caches by a table's bytes stay small whatever the log's length. Tolerant
    of another thread having dropped that entry already."""
    if len(cache) >= size:
        cache.pop(next(iter(cache)), None)
    cache[key] = value


class ColourFrame:
    """One image's colours, computed once and shared by the shoe detector and the colour evidence.

    ``ColourFrame(image, bins)``: ``image`` BGR (H, W, 3) uint8 (or a :class:`fusetrack.messages.Image`),
    ``bins`` m. One ``cv2.cvtColor`` to HSV and one compiled pass (:func:`fusetrack.vision._kernels.frame_codes`)
    give every pixel its colour code ``(h·m + s)·VALUE_BINS + v`` (uint8: its H, S and V bins as OpenCV bins them,
    read back from ``cv2.calcBackProject``; m² · VALUE_BINS ≤ 256 codes), and its H-S code ``(h·m + s)·VALUE_BINS``
    the same without the V bin. Then
    a back-projection of any table is one ``cv2.LUT`` (per code the value ``cv2.calcBackProject`` gives that bin),
    and a region's histogram one 256-bin ``cv2.calcHist`` of its codes, folded: the same numbers as
    :func:`back_project` and :func:`colour_histogram` on the image, at a fraction of their cost (tested against
    them). With more than 8 bins the codes do not fit a byte and the frame falls back on those functions.

    ``hsv`` (H, W, 3) uint8 the image in HSV; ``hs_codes``, ``codes`` (H, W) uint8, None on the fallback;
    ``shape`` (H, W).
    """

    def __init__(self, image: object, bins: int = DEFAULT_BINS, hsv: NDArray[np.uint8] | None = None) -> None:
        self.bins = _check_bins(bins)
        # ``hsv``: the image already in HSV (:meth:`with_exposure`), ``image`` then unused
        self.hsv = to_hsv(image) if hsv is None else hsv
        self.shape: tuple[int, int] = self.hsv.shape[:2]
        self._achromatic: NDArray[np.uint8] | None = None
        self._codes: NDArray[np.uint8] | None = None
        self._image_hist: dict[bool, NDArray[np.float64]] = {}
        #: per-frame results of the callers' colour models (vision.shoes.likelihood_table), by reference and setting
        self._memo: dict[tuple, object] = {}
        #: (H, W) uint8 the H-S codes, made from the codes when asked for (hs_codes)
        self._hs_codes: NDArray[np.uint8] | None = None
        #: (256, 1) float32 the counts of the codes of every other pixel of every other row (image_histogram's)
        self._code_counts: NDArray[np.float32] | None = None
        if self.bins * self.bins * VALUE_BINS <= 256:
            if self.bins not in _CODE_TABLES:
                _CODE_TABLES[self.bins] = _code_tables(self.bins)
            # one compiled pass (vision._kernels.frame_codes): each pixel's H-S code (the cv2.calcBackProject of the
            # code table, read back per (H, S) pair) plus its V bin, and the counts of the image histogram's pixels
            from fusetrack.vision._kernels import kernels

            codes = np.empty(self.shape, np.uint8)
            counts = np.zeros(256, np.int64)
            kernels().frame_codes(self.hsv, _pair_codes(self.bins), _CODE_TABLES[self.bins][1], codes, counts)
            self._codes = codes
            self._code_counts = counts.astype(np.float32).reshape(256, 1)  # float32, as cv2.calcHist counts

    def with_exposure(self, gain: float) -> ColourFrame:
        """This image as it would be under ``gain`` × its exposure: V scaled by ``gain`` (rounded, saturating at
        255), H and S as they are (a gain on B, G and R keeps their ratios, so their hue and saturation, where no
        channel saturates). A new frame of the same bins; the value bins (:data:`VALUE_BINS`, absolute grey levels)
        are what it moves."""
        import cv2

        if not (math.isfinite(gain) and gain > 0):
            raise InputError(f"exposure gain {gain!r}: must be a positive number")
        lut = np.clip(np.rint(np.arange(256) * gain), 0, 255).astype(np.uint8)
        hsv = self.hsv.copy()
        hsv[..., 2] = cv2.LUT(np.ascontiguousarray(self.hsv[..., 2]), lut)
        return ColourFrame(None, self.bins, hsv=hsv)

    @property
    def hs_codes(self) -> NDArray[np.uint8] | None:
        """(H, W) uint8 the H-S codes ``(h·m + s)·VALUE_BINS`` (V bin 0: the codes without their V bin, the low bits;
        made on first use); None on the fallback (more than 8 bins)."""
        if self._hs_codes is None and self._codes is not None:
            self._hs_codes = self._codes & np.uint8(256 - VALUE_BINS)  # VALUE_BINS is a power of two
        return self._hs_codes

    @property
    def codes(self) -> NDArray[np.uint8] | None:
        """(H, W) uint8 the full codes ``(h·m + s)·VALUE_BINS + v``; None on the fallback."""
        return self._codes

    def _codes_for(self, value: bool) -> NDArray[np.uint8] | None:
        # the full codes for H-S tables too: a code's H-S table entry (_per_code) and H-S bin (_fold_index) do not
        # depend on its V bin, so they give what the H-S codes would, without making them
        return self._codes

    @property
    def achromatic(self) -> NDArray[np.uint8]:
        """:func:`achromatic_hsv` of the image (made on first use: the codes do not need it)."""
        if self._achromatic is None:
            self._achromatic = achromatic_hsv(self.hsv)
        return self._achromatic

    def _check(self, table: ArrayLike) -> tuple[NDArray[np.float64], bool]:
        ref = check_reference(table)
        if ref.shape[1] != self.bins:
            raise InputError(f"reference histogram: {ref.shape[1]} bins, the colour frame has {self.bins}")
        return ref, has_value_bins(ref)

    def _per_code(self, table: NDArray[np.float64], value: bool) -> NDArray[np.float64]:
        """(256,) per code, the table's entry of that code's bin (value bins for the achromatic codes)."""
        h, s, v = _CODE_TABLES[self.bins][2:]
        h = np.minimum(h, self.bins - 1)  # codes past m² · VALUE_BINS do not occur: any bin will do
        if not value:
            return table[h, s]
        # achromatic (S bin 0, or dark: V bin 0, which achromatic_hsv sends to S 0): the value row at V's bin
        achromatic = (s == 0) | (v == 0)
        return np.where(achromatic, table[self.bins, np.where(s == 0, v, 0)], table[h, s])

    def _lut_u8(self, ref: NDArray[np.float64], value: bool, scale_to_max: bool) -> NDArray[np.uint8]:
        """(256,) uint8 per code: the value ``cv2.calcBackProject`` writes for it (:func:`back_project`'s table
        scaled to 0-255 in float32, rounded to nearest as OpenCV's ``saturate_cast``). Remembered by table (the
        reference's is asked for every frame; read-only, shared)."""
        key = (self.bins, value, scale_to_max, ref.shape, ref.tobytes())
        lut = _LUT_CACHE.get(key)
        if lut is None:
            top = ref.max() if scale_to_max else 1.0
            scaled = (np.clip(ref / top, 0.0, 1.0) * 255.0).astype(np.float32)
            per_code = self._per_code(scaled.astype(np.float64), value).astype(np.float32)
            lut = np.clip(np.rint(per_code), 0, 255).astype(np.uint8)
            lut.flags.writeable = False
            remember(_LUT_CACHE, key, lut)  # the per-frame posteriors too: the newest kept only
        return lut

    def back_project(self, table: ArrayLike, scale_to_max: bool = True) -> NDArray[np.float32]:
        """:func:`back_project` of ``table`` ((m, m) or (m + 1, m)) onto this image: (H, W) float32 in [0, 1]."""
        return self.projector(table, scale_to_max)(0, self.shape[0], 0, self.shape[1])

    def projector(
        self, table: ArrayLike, scale_to_max: bool = True
    ) -> Callable[[int, int, int, int], NDArray[np.float32]]:
        """:meth:`back_project` of a part of the image: ``f(v0, v1, u0, u1)`` → the back-projection (float32) of rows
        v0…v1−1 and columns u0…u1−1, computed when asked (the colour evidence needs only where the particles are)."""
        import cv2

        ref, value = self._check(table)
        codes = self._codes_for(value)
        if codes is None:
            whole = back_project(self.achromatic if value else self.hsv, ref, scale_to_max, prepared=value)
            return lambda v0, v1, u0, u1: whole[v0:v1, u0:u1]
        lut = self._lut_u8(ref, value, scale_to_max).astype(np.float32) / np.float32(255.0)
        return lambda v0, v1, u0, u1: cv2.LUT(codes[v0:v1, u0:u1], lut)

    def counts_projector(
        self, table: ArrayLike, scale_to_max: bool = True
    ) -> tuple[Callable[[int, int, int, int], NDArray], float, int]:
        """:meth:`projector` as the integers ``cv2.calcBackProject`` writes (0-255, uint8) and their scale 1/255, so
        that sums over boxes are exact integers (an integral image of int32, 3× cheaper than of float64); with the
        frame's fallback (no codes) the float32 back-projection and scale 1. Also the integral's ``sdepth``."""
        import cv2

        ref, value = self._check(table)
        codes = self._codes_for(value)
        if codes is None:
            return self.projector(ref, scale_to_max), 1.0, cv2.CV_64F
        lut = self._lut_u8(ref, value, scale_to_max)
        return (lambda v0, v1, u0, u1: cv2.LUT(codes[v0:v1, u0:u1], lut)), 1.0 / 255.0, cv2.CV_32S

    def at_least(self, table: ArrayLike, level: float) -> NDArray[np.uint8]:
        """(H, W) uint8, 1 where ``back_project(table, scale_to_max=False) >= level``, else 0 (one look-up per
        pixel, :func:`fusetrack.vision._kernels.lut`)."""
        from fusetrack.vision._kernels import kernels

        ref, value = self._check(table)
        codes = self._codes_for(value)
        if codes is None:
            return (self.back_project(ref, scale_to_max=False) >= level).astype(np.uint8)
        values = self._lut_u8(ref, value, False).astype(np.float32) / np.float32(255.0)
        out = np.empty(self.shape, np.uint8)
        kernels().lut(codes, (values >= level).astype(np.uint8), out)  # cv2.LUT's, 1.3x faster here
        return out

    def histogram(
        self, value: bool, mask: ArrayLike | None = None, box: tuple[int, int, int, int] | None = None
    ) -> NDArray[np.float64]:
        """:func:`colour_histogram` (sum 1; (m + 1, m) with ``value``, else (m, m)) of the pixels inside ``box``
        (u0, v0, width, height) [px] (None: the whole image) where ``mask`` (the box's shape; None: all) is
        non-zero."""
        import cv2

        u0, v0, w, h = (0, 0, self.shape[1], self.shape[0]) if box is None else box
        codes = self._codes_for(value)
        if codes is None:
            src = (self.achromatic if value else self.hsv)[v0 : v0 + h, u0 : u0 + w]
            return colour_histogram(src, mask, self.bins, value, prepared=value)
        m = mask if isinstance(mask, np.ndarray) and mask.dtype == np.uint8 and mask.shape == (h, w) else \
            _mask_u8(mask, (h, w))  # a uint8 mask is used as it is (non-zero = inside, as calcHist reads it)
        counts = cv2.calcHist([codes[v0 : v0 + h, u0 : u0 + w]], [0], m, [256], [0.0, 256.0])
        return self._fold_counts(counts, value)

    def _fold_counts(self, counts: NDArray[np.float32], value: bool) -> NDArray[np.float64]:
        """(256,) counts per code → the histogram (sum 1) of :func:`colour_histogram`: each code's count added into
        its bin (integer counts: exact sums, the same numbers as binning the pixels themselves)."""
        b = self.bins
        shape = (b + 1, b) if value else (b, b)
        index = self._fold_index(value)
        hist = np.bincount(index, weights=counts.reshape(-1), minlength=shape[0] * shape[1]).reshape(shape)
        total = hist.sum()
        return hist / total if total > 0 else hist

    def _fold_index(self, value: bool) -> NDArray[np.int64]:
        """(256,) per code, its flat bin in the (m, m) H-S histogram, or with ``value`` in the (m + 1, m) H-S plus
        value histogram (module doc: achromatic codes, S bin 0 or dark, go to the value row at their V bin, 0 when
        dark)."""
        key = (self.bins, value)
        if key not in _FOLD_INDEX:
            b = self.bins
            h, s, v = _CODE_TABLES[b][2:]
            h = np.minimum(h, b - 1)  # codes past m² · VALUE_BINS never occur (zero counts): any bin will do
            index = h * b + s
            if value:
                achromatic = (s == 0) | (v == 0)
                index = np.where(achromatic, b * b + np.where(s == 0, v, 0), index)
            _FOLD_INDEX[key] = index
        return _FOLD_INDEX[key]

    def memo(self, key: tuple, make: Callable[[], _Result]) -> _Result:
        """``make()`` once per frame and ``key`` (hashable: a caller's reference bytes and settings), then its
        result again: the detector and the colour evidence both ask for the same colour model of one frame."""
        if key not in self._memo:
            self._memo[key] = make()
        return self._memo[key]  # type: ignore[return-value]

    def image_histogram(self, value: bool) -> NDArray[np.float64]:
        """The histogram of every other pixel of every other row (the image's colour distribution, the
        background model of :func:`fusetrack.vision.shoes.likelihood_table`); made once per frame."""
        if value not in self._image_hist:
            if self._codes is None:
                src = self.achromatic if value else self.hsv
                hist = colour_histogram(np.ascontiguousarray(src[::2, ::2]), None, self.bins, value, prepared=value)
            else:  # the counts of codes[::2, ::2], made with the codes (the H-S histogram folds the same codes)
                hist = self._fold_counts(self._code_counts, value)
            self._image_hist[value] = hist
        return self._image_hist[value]


def check_reference(reference: ArrayLike, bins: int | None = None) -> NDArray[np.float64]:
    """``reference`` as float64 (m, m) or (m + 1, m), m ≥ 2 (m = ``bins`` when given: the detector's own bin
    count), finite, non-negative, not all zero; else :class:`InputError`."""
    ref = np.asarray(reference, dtype=np.float64)
    if bins is not None and ref.shape not in ((bins, bins), (bins + 1, bins)):
        raise InputError(f"reference histogram: expected shape ({bins}, {bins}) or ({bins + 1}, {bins}) for {bins} "
                         f"bins, got {ref.shape}")
    if ref.ndim != 2 or ref.shape[1] < 2 or ref.shape[0] not in (ref.shape[1], ref.shape[1] + 1):
        raise InputError(f"reference histogram: expected shape (m, m) or (m + 1, m), got {ref.shape}")
    key = (ref.shape, ref.tobytes())  # the same reference is checked several times a frame: once is enough
    if key in _CHECKED:
        return ref
    if not np.all(np.isfinite(ref)) or np.any(ref < 0) or ref.max() <= 0:
        raise InputError("reference histogram: needs finite non-negative values, not all zero")
    remember(_CHECKED, key, None)
    return ref


#: check_reference's tables that passed, by (shape, bytes), oldest first
_CHECKED: dict[tuple, None] = {}
