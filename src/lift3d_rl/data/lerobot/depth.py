"""How LeRobot stores depth, both ways: units, 12-bit video codes, info.json's fields.

Read: :func:`depth_encoding` tells from a feature's info.json entry how its depth is stored
(:class:`DepthEncoding`: raw units of ``depth_unit``, or LeRobot's 12-bit codes on a log or
linear scale) and refuses what cannot be told, never guessing. Write: :func:`quantize_depth`
(metres -> ``uint16`` units) and :func:`depth_codes` (metres -> LeRobot's codes, the
inverse of :meth:`DepthEncoding.to_stored`) with LeRobot's default quantisation
:data:`LEROBOT_DEPTH_VIDEO`. The reader (:mod:`lift3d_rl.data.lerobot.reader`) and the
writer (:mod:`lift3d_rl.data.lerobot.writer`) both take these from here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lift3d_rl.data.storage import DatasetError

__all__ = ["DEPTH_CODE_MAX", "DEPTH_UNITS", "LEROBOT_DEPTH_VIDEO", "DepthEncoding",
           "depth_codes", "depth_encoding", "is_depth_feature", "quantize_depth"]

DEPTH_UNITS = {"mm": 0.001, "m": 1.0}
"""LeRobot's ``info.depth_unit`` values and the metres per stored unit they name."""
DEPTH_CODE_MAX = 4095  # LeRobot's depth codes are 12-bit whatever the pixel format
_QUANT_FIELDS = ("video.depth_min", "video.depth_max", "video.shift", "video.use_log")
_GRAY_BITS = {"gray": 8, "gray10le": 10, "gray12le": 12, "gray14le": 14, "gray16le": 16}


def is_depth_feature(feature: Mapping[str, Any]) -> bool:
    """LeRobot's test: ``info.is_depth_map`` (0.6) or the older ``info.video.is_depth_map``."""
    info = feature.get("info") or {}
    video_info = feature.get("video_info") or {}
    return bool(info.get("is_depth_map") or info.get("video.is_depth_map")
                or video_info.get("video.is_depth_map"))


@dataclass(frozen=True)
class DepthEncoding:
    """How one depth feature stores depth, as its info.json entry records it.

    ``kind``: ``"raw"`` (the stored values are the depth in ``unit``: images, arrays,
    16-bit linear videos), ``"log"`` or ``"linear"`` (LeRobot's 12-bit codes, quantised
    between ``depth_min`` and ``depth_max`` metres, on a log scale shifted by ``shift``
    or linearly). ``bits``: bits per video sample (0 for images and arrays). ``unit``:
    LeRobot's ``depth_unit`` (``"mm"``, ``"m"``, or None where it is not recorded).
    """

    kind: str = "raw"
    bits: int = 0
    unit: str | None = None
    depth_min: float = 0.0
    depth_max: float = 0.0
    shift: float = 0.0

    @property
    def pix_fmt(self) -> str:
        """The raw pixel format to decode the video to (native bits, no rescaling)."""
        return {8: "gray", 16: "gray16le"}.get(self.bits, f"gray{self.bits}le")

    def to_stored(self, values: np.ndarray) -> np.ndarray:
        """Decoded samples -> depth in ``unit`` (float32; 0 stays 0 = no reading).

        LeRobot's code ``c`` is depth ``exp(log(min + shift) + c * step) - shift`` metres
        (log) or ``min + c * step`` (linear), ``step`` a 4095th of the range; code 0 is
        everything at or below ``depth_min``, zero (no reading) included, so it becomes 0.
        """
        if self.kind == "raw":
            return values
        codes = np.asarray(values, dtype=np.float64)
        if self.kind == "log":
            low, high = math.log(self.depth_min + self.shift), math.log(self.depth_max + self.shift)
            metres = np.exp(low + codes * ((high - low) / DEPTH_CODE_MAX)) - self.shift
        else:
            metres = self.depth_min + codes * ((self.depth_max - self.depth_min) / DEPTH_CODE_MAX)
        metres = np.clip(metres, self.depth_min, self.depth_max)
        metres[codes <= 0] = 0.0
        scale = 1.0 / DEPTH_UNITS[self.unit or "mm"]
        return (metres * scale).astype(np.float32)


def depth_encoding(features: Mapping[str, Any], key: str, where: str | Path) -> DepthEncoding:
    """The :class:`DepthEncoding` of feature ``key`` of ``where`` (an info.json path).

    Raises:
        DatasetError: an unknown ``depth_unit`` or depth pixel format, a video of LeRobot
            codes without its quantisation parameters, or parameters out of range; the
            message names the info.json field.
    """
    feature = features[key]
    info = feature.get("info") or {}
    field = f"{where}: features[{key!r}].info"
    unit = info.get("depth_unit")
    if unit is not None and unit not in DEPTH_UNITS:
        raise DatasetError(f"{field}['depth_unit'] is {unit!r}; LeRobot records "
                           f"{sorted(DEPTH_UNITS)} (millimetres for integer frames, metres "
                           "for float frames): fix the field")
    if feature.get("dtype") != "video":
        return DepthEncoding(unit=unit)
    pix_fmt = str(info.get("video.pix_fmt", ""))
    if pix_fmt not in _GRAY_BITS:
        raise DatasetError(f"{field}['video.pix_fmt'] is {pix_fmt or None!r}: not a depth "
                           f"video encoding this reader knows (one-channel {sorted(_GRAY_BITS)})"
                           "; re-encode the depth video (LeRobot: gray12le HEVC) or store depth "
                           "as images")
    bits = _GRAY_BITS[pix_fmt]
    if not any(info.get(f) is not None for f in _QUANT_FIELDS):
        return _unquantised_video(field, pix_fmt, bits, unit)
    return _quantised_video(info, field, pix_fmt, bits, unit)


def _unquantised_video(field: str, pix_fmt: str, bits: int, unit: str | None) -> DepthEncoding:
    """A depth video without quantisation parameters: linear 16-bit units, else refused."""
    if bits == 16:  # linear units, losslessly (FFV1, ...): nothing to dequantise
        return DepthEncoding(bits=bits, unit=unit)
    if bits < 12:
        raise DatasetError(f"{field}['video.pix_fmt'] is {pix_fmt}: {bits} bits per sample "
                           "is not a depth encoding (neither linear 16-bit units nor "
                           "LeRobot's 12-bit codes); re-encode the depth video")
    raise DatasetError(
        f"{field} has a {bits}-bit depth video ({pix_fmt}) but no quantisation parameters "
        f"({', '.join(_QUANT_FIELDS)}): its samples are LeRobot's quantised codes, not "
        "linear depth units, and cannot be decoded without them. Add the parameters the "
        "recorder used (LeRobot's defaults: video.depth_min 0.01, video.depth_max 10.0, "
        "video.shift 3.5, video.use_log true) to that entry of info.json")


def _quantised_video(info: Mapping[str, Any], field: str, pix_fmt: str, bits: int,
                     unit: str | None) -> DepthEncoding:
    """A video of LeRobot's 12-bit codes: its quantisation parameters, checked."""
    given = [f for f in _QUANT_FIELDS if info.get(f) is not None]
    use_log = info.get("video.use_log")
    needed = ["video.depth_min", "video.depth_max", "video.use_log"]
    needed += ["video.shift"] if use_log else []
    missing = [f for f in needed if info.get(f) is None]
    if missing:
        raise DatasetError(f"{field} records {given} but not {missing}: the depth codes "
                           "cannot be dequantised without them; add them to info.json")
    if not isinstance(use_log, bool):
        raise DatasetError(f"{field}['video.use_log'] is {use_log!r}; expected true or false")
    if bits < 12:
        raise DatasetError(f"{field}: {pix_fmt} ({bits} bits) cannot hold LeRobot's 12-bit "
                           "depth codes; fix 'video.pix_fmt' or re-encode the video")
    try:
        low, high = float(info["video.depth_min"]), float(info["video.depth_max"])
        shift = float(info.get("video.shift") or 0.0)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"{field}: video.depth_min/depth_max/shift must be numbers "
                           f"({err})") from None
    if not (math.isfinite(low) and math.isfinite(high) and 0 <= low < high):
        raise DatasetError(f"{field}: need 0 <= video.depth_min < video.depth_max (metres), "
                           f"got {low} and {high}")
    if use_log and low + shift <= 0:
        raise DatasetError(f"{field}: video.depth_min + video.shift must be > 0 for log "
                           f"quantisation, got {low} + {shift}")
    return DepthEncoding(kind="log" if use_log else "linear", bits=bits, unit=unit,
                         depth_min=low, depth_max=high, shift=shift)


LEROBOT_DEPTH_VIDEO: Mapping[str, Any] = {"depth_min": 0.01, "depth_max": 10.0, "shift": 3.5,
                                          "use_log": True}
"""LeRobot 0.6's default depth quantisation (``configs/video.py::DepthEncoderConfig``)."""

def quantize_depth(depth_m: np.ndarray, depth_scale: float = 0.001,
                   max_depth: float = math.inf) -> np.ndarray:
    """Metres -> ``uint16`` units (0 where there is no reading), rounded to nearest."""
    d = np.asarray(depth_m, dtype=np.float64)
    bad = ~np.isfinite(d) | (d <= 0) | (d >= max_depth)
    units = np.rint(np.where(bad, 0.0, d) / depth_scale)
    if units.max(initial=0) > 65535:
        raise ValueError(f"depth up to {units.max() * depth_scale:.3f} m does not fit uint16 "
                         f"with depth_scale {depth_scale}; pass max_depth or a larger scale")
    return units.astype(np.uint16)


def depth_codes(depth_m: np.ndarray, depth_min: float, depth_max: float, shift: float = 0.0,
                use_log: bool = True) -> np.ndarray:
    """Depth (metres; 0 = no reading) -> LeRobot's 12-bit codes (``uint16`` 0..4095).

    The inverse of :meth:`DepthEncoding.to_stored`: the
    depth's place between ``depth_min`` and ``depth_max`` (on a log scale of depth +
    ``shift`` when ``use_log``), rounded to one of 4096 codes; 0 and everything at or
    below ``depth_min`` is code 0.
    """
    d = np.asarray(depth_m, dtype=np.float64)
    if use_log:
        low, high = math.log(depth_min + shift), math.log(depth_max + shift)
        with np.errstate(divide="ignore", invalid="ignore"):
            norm = (np.log(np.maximum(d + shift, 1e-12)) - low) / (high - low)
    else:
        norm = (d - depth_min) / (depth_max - depth_min)
    return np.rint(np.nan_to_num(norm, nan=0.0) * DEPTH_CODE_MAX).clip(
        0, DEPTH_CODE_MAX).astype(np.uint16)
