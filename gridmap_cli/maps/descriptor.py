"""The map_server / Nav2 YAML descriptor: writing it, and reading it back strictly.

Written keys, in Nav2's order::

    image: map.pgm
    mode: trinary
    resolution: 0.05
    origin: [-12.5, -3.025, 0.0]
    negate: 0
    occupied_thresh: 0.65
    free_thresh: 0.196

* ``image`` is the image's basename, resolved by every loader against the YAML's folder.
* In ``trinary`` mode the thresholds are always ``0.65`` / ``0.196`` (Nav2 PR #5278; ROS 1
  map_saver hard-codes them too): the image holds only 254/0/205, and with these values
  205 reloads as unknown under both the strict (ROS 1, Humble) and the non-strict (Nav2
  main) loaders, whatever saver thresholds drew the image. ``scale`` and ``raw`` write the
  user's thresholds.
* Floats are written shortest-round-trip (Python ``repr``), never with a fixed number of
  decimals or significant digits (Nav2 PR #5398: ``12345.123`` once became ``1.23e+03``).
  An exponent form gets a ``.0`` mantissa (``1.0e-07``) so YAML 1.1 parsers such as PyYAML
  read it as a float, not a string.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gridmap_cli.errors import InputError, ParameterError, quoted
from gridmap_cli.maps.conventions import MODES
from gridmap_cli.maps.raster import normalize_mode, validate_thresholds
from gridmap_cli.safe_yaml import load_yaml, read_yaml_text

TRINARY_OCCUPIED_THRESH = 0.65
"""The occupied threshold written for trinary maps."""
TRINARY_FREE_THRESH = 0.196
"""The free threshold written for trinary maps (205 → 0.19608 > 0.196 → unknown)."""

_PLAIN_SCALAR = re.compile(r"[A-Za-z0-9_./][A-Za-z0-9_./ +-]*")
_YAML_RESERVED = {"", "~", "null", "true", "false", "yes", "no", "on", "off", "y", "n"}


def format_float(value: float) -> str:
    """Return the shortest text that reads back as exactly ``value`` in YAML 1.1 and 1.2.

    Raises:
        ParameterError: ``value`` is NaN or infinite (no map loader accepts those).
    """
    number = float(value)
    if not math.isfinite(number):
        raise ParameterError(f"cannot write a non-finite number ({number}) in a map YAML")
    text = repr(number)
    if "e" in text:
        mantissa, exponent = text.split("e")
        if "." not in mantissa:
            mantissa += ".0"
        if exponent[0] not in "+-":
            exponent = "+" + exponent
        text = f"{mantissa}e{exponent}"
    return text


def _format_string(text: str) -> str:
    if (
        _PLAIN_SCALAR.fullmatch(text)
        and not text.endswith(" ")
        and (text.lower() not in _YAML_RESERVED)
    ):
        try:
            float(text)
        except ValueError:
            return text
    return json.dumps(text)  # a JSON string is a valid YAML double-quoted scalar


SAVER_COMMENT = "# gridmap: image drawn with saver thresholds"
_SAVER_RE = re.compile(
    r"^# gridmap: image drawn with saver thresholds occupied_thresh=(\S+) free_thresh=(\S+)$",
    re.MULTILINE,
)


def saver_thresholds(text: str) -> tuple[float, float] | None:
    """The saver thresholds gridmap recorded in a YAML's comment, if any (else None)."""
    match = _SAVER_RE.search(text)
    if match is None:
        return None
    try:
        return float(match.group(1)), float(match.group(2))
    except ValueError:
        return None


def descriptor_thresholds(
    mode: str, occupied_thresh: float, free_thresh: float
) -> tuple[float, float]:
    """Return the ``(occupied_thresh, free_thresh)`` the YAML carries for ``mode``."""
    if normalize_mode(mode) == "trinary":
        return TRINARY_OCCUPIED_THRESH, TRINARY_FREE_THRESH
    return validate_thresholds(occupied_thresh, free_thresh)


def format_map_yaml(
    image: str,
    *,
    mode: str,
    resolution: float,
    origin: tuple[float, float],
    occupied_thresh: float,
    free_thresh: float,
    yaw: float = 0.0,
) -> str:
    """Return the text of a map descriptor.

    Args:
        image: image file name as written (a basename, relative to the YAML).
        mode: ``trinary``, ``scale`` or ``raw``.
        resolution: metres per cell (> 0).
        origin: world ``(x, y)`` of the lower-left corner of cell ``(0, 0)``.
        occupied_thresh: saver occupied threshold (replaced by 0.65 in trinary mode).
        free_thresh: saver free threshold (replaced by 0.196 in trinary mode).
        yaw: ``origin[2]``; consumers ignore it, gridmap writes 0.0.

    Raises:
        ParameterError: empty image name, bad mode or thresholds, resolution <= 0, or a
            non-finite number.
    """
    name = normalize_mode(mode)
    if not image:
        raise ParameterError("the map YAML needs an image file name")
    if not (math.isfinite(float(resolution)) and float(resolution) > 0):
        raise ParameterError(f"resolution must be a positive number, got {resolution}")
    occ, free = descriptor_thresholds(name, occupied_thresh, free_thresh)
    x, y = origin
    text = (
        f"image: {_format_string(image)}\n"
        f"mode: {name}\n"
        f"resolution: {format_float(resolution)}\n"
        f"origin: [{format_float(x)}, {format_float(y)}, {format_float(yaw)}]\n"
        "negate: 0\n"
        f"occupied_thresh: {format_float(occ)}\n"
        f"free_thresh: {format_float(free)}\n"
    )
    if (occ, free) != (occupied_thresh, free_thresh):
        # map_server ignores comments; gridmap reads this back to classify the .npy's
        # 0..100 values exactly as the image was drawn.
        text += (
            f"{SAVER_COMMENT} occupied_thresh={format_float(occupied_thresh)} "
            f"free_thresh={format_float(free_thresh)}\n"
        )
    return text


@dataclass(frozen=True)
class MapDescriptor:
    """A parsed map YAML.

    Attributes:
        path: the YAML file (``~/`` expanded).
        image: the ``image`` value as written.
        image_path: the image resolved against the YAML's folder (``~/`` expanded).
        mode: ``trinary``, ``scale`` or ``raw`` (``trinary`` when the key is absent).
        resolution: metres per pixel.
        origin: ``(x, y)`` of the lower-left corner of the lower-left pixel.
        yaw: ``origin[2]`` in radians.
        negate: 0 or 1.
        occupied_thresh: the YAML's occupied threshold.
        free_thresh: the YAML's free threshold.
    """

    path: Path
    image: str
    image_path: Path
    mode: str
    resolution: float
    origin: tuple[float, float]
    yaw: float
    negate: int
    occupied_thresh: float
    free_thresh: float
    saver_thresholds: tuple[float, float] | None = None


def expand_home(path: str | Path) -> Path:
    """Expand a leading ``~/`` (as Nav2's ``expand_user_home_dir_if_needed``), else unchanged."""
    text = str(path)
    if text.startswith("~/") or text == "~":
        return Path(text).expanduser()
    return Path(text)


def _number(path: Path, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise InputError(f"{path}: key '{key}' must be a number, got {quoted(value)}")
    try:
        number = float(value)
    except ValueError:
        raise InputError(f"{path}: key '{key}' must be a number, got {quoted(value)}") from None
    if not math.isfinite(number):
        raise InputError(f"{path}: key '{key}' must be finite, got {quoted(value)}")
    return number


def _negate(path: Path, value: Any) -> int:
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int):
        return 1 if value else 0
    if isinstance(value, str):
        text = value.strip().lower()
        if text in ("true", "false"):
            return int(text == "true")
        try:
            return 1 if int(text) else 0
        except ValueError:
            pass
    raise InputError(f"{path}: key 'negate' must be 0 or 1, got {quoted(value)}")


def parse_map_yaml(path: str | Path) -> MapDescriptor:
    """Read and check a map_server / Nav2 map YAML, as Nav2's ``loadMapYaml`` does.

    Required keys: ``image`` (non-empty), ``resolution`` (> 0), ``origin`` (exactly 3
    numbers), ``negate``, ``occupied_thresh``, ``free_thresh``; ``mode`` is optional
    (default ``trinary``, case-insensitive). The image file itself is not opened here.

    Raises:
        InputError: the file is missing or unreadable, is not YAML, or a key is missing
            or malformed; the message names the file and the key.
    """
    yaml_path = expand_home(path)
    if not str(path):
        raise InputError("no map YAML file name given")
    try:
        text = read_yaml_text(yaml_path)
    except FileNotFoundError:
        raise InputError(f"{yaml_path}: map YAML does not exist") from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{yaml_path}: cannot read map YAML: {err}") from err
    doc = load_yaml(yaml_path, text)
    if not isinstance(doc, dict):
        raise InputError(f"{yaml_path}: a map YAML must be a mapping of keys, got {doc!r:.60}")

    for key in ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"):
        if key not in doc or doc[key] is None:
            raise InputError(f"{yaml_path}: missing key '{key}'")

    image = doc["image"]
    if not isinstance(image, str) or not image.strip():
        raise InputError(
            f"{yaml_path}: key 'image' must be a non-empty file name, got {quoted(image)}"
        )
    image_path = expand_home(image)
    if not image_path.is_absolute():
        image_path = yaml_path.parent / image_path

    resolution = _number(yaml_path, "resolution", doc["resolution"])
    if resolution <= 0:
        raise InputError(
            f"{yaml_path}: key 'resolution' must be positive, got {quoted(resolution)}"
        )

    origin = doc["origin"]
    if not isinstance(origin, (list, tuple)) or len(origin) != 3:
        raise InputError(
            f"{yaml_path}: key 'origin' must have 3 elements [x, y, yaw], got {quoted(origin)}"
        )
    ox, oy, yaw = (_number(yaml_path, "origin", v) for v in origin)

    mode_value = doc.get("mode", "trinary")
    if mode_value is None:
        mode_value = "trinary"
    if not isinstance(mode_value, str) or mode_value.strip().lower() not in MODES:
        raise InputError(
            f"{yaml_path}: key 'mode' must be one of {', '.join(MODES)}, got {quoted(mode_value)}"
        )

    return MapDescriptor(
        path=yaml_path,
        image=image,
        image_path=image_path,
        mode=mode_value.strip().lower(),
        resolution=resolution,
        origin=(ox, oy),
        yaw=yaw,
        negate=_negate(yaml_path, doc["negate"]),
        occupied_thresh=_number(yaml_path, "occupied_thresh", doc["occupied_thresh"]),
        free_thresh=_number(yaml_path, "free_thresh", doc["free_thresh"]),
        saver_thresholds=saver_thresholds(text),
    )
