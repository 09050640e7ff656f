"""Length units of a LAS file's coordinate reference system: GeoTIFF keys and WKT, no pyproj.

``crs_units(geokeys, doubles, wkt, prefer_wkt)`` answers "how many metres is one unit of
x/y and of z?" from what the file states:

* GeoTIFF keys (LASF_Projection 34735 / 34736): ``GTModelTypeGeoKey`` (1024; 2 = geographic),
  ``ProjLinearUnitsGeoKey`` (3076), ``ProjLinearUnitSizeGeoKey`` (3077, for user-defined
  units), ``VerticalUnitsGeoKey`` (4099) and ``ProjectedCSTypeGeoKey`` (3072) when no unit key
  is given (UTM zones and other EPSG systems known to be in metres).
* OGC WKT (LASF_Projection 2112, WKT1 or WKT2): the ``UNIT`` / ``LENGTHUNIT`` of the projected
  CRS and of the vertical CRS of a compound one.

A vertical unit that is not stated is taken to be the horizontal one (the convention of
LAS writers; a note says so). Geographic coordinates (degrees) cannot be mapped in metres and
raise; so does a CRS whose unit cannot be told. Every answer comes with notes for the user.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

__all__ = ["UNIT_CODES", "CrsUnits", "UnitError", "crs_units", "parse_units_option", "wkt_tree"]

#: EPSG unit-of-measure codes (GeoTIFF keys 3076 / 4099) → (name, metres per unit)
UNIT_CODES: dict[int, tuple[str, float]] = {
    9001: ("metre", 1.0),
    9002: ("international foot", 0.3048),
    9003: ("US survey foot", 1200.0 / 3937.0),
    9005: ("Clarke's foot", 0.3047972654),
    9014: ("fathom", 1.8288),
    9030: ("nautical mile", 1852.0),
    9036: ("kilometre", 1000.0),
    9037: ("Clarke's yard", 0.9143917962),
    9040: ("British yard (Sears 1922)", 0.914398414616029),
    9041: ("British foot (Sears 1922)", 0.304799471538676),
    9080: ("Indian foot", 0.304799510248147),
    9093: ("statute mile", 1609.344),
    9094: ("Gold Coast foot", 0.304799710181508),
    9095: ("British foot (1936)", 0.3048007491),
    9096: ("yard", 0.9144),
}
_ANGULAR = {9101, 9102, 9103, 9104, 9105, 9106, 9107, 9108, 9109, 9110, 9122}
_USER_DEFINED = 32767

#: names used in WKT UNIT[...] / option values → metres per unit
_UNIT_NAMES: dict[str, float] = {
    "m": 1.0,
    "metre": 1.0,
    "meter": 1.0,
    "metres": 1.0,
    "meters": 1.0,
    "ft": 0.3048,
    "foot": 0.3048,
    "feet": 0.3048,
    "international foot": 0.3048,
    "international_foot": 0.3048,
    "us-ft": 1200.0 / 3937.0,
    "us_ft": 1200.0 / 3937.0,
    "ftus": 1200.0 / 3937.0,
    "foot_us": 1200.0 / 3937.0,
    "us survey foot": 1200.0 / 3937.0,
    "us_survey_foot": 1200.0 / 3937.0,
    "foot (us survey)": 1200.0 / 3937.0,
    "km": 1000.0,
    "kilometre": 1000.0,
}


class UnitError(ValueError):
    """The file's CRS gives no usable length unit (geographic degrees, unknown code, no unit)."""


@dataclass(frozen=True)
class CrsUnits:
    """Metres per file unit along x/y (``horizontal``) and z (``vertical``), and how that was decided."""

    horizontal: float
    vertical: float
    horizontal_name: str
    vertical_name: str
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def is_metric(self) -> bool:
        return self.horizontal == 1.0 and self.vertical == 1.0


def parse_units_option(value: str | float) -> tuple[str, float]:
    """A user's ``units`` option: ``m``, ``ft``, ``us-ft``, ``km`` … or metres per unit as a number."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        number = float(value)
        name = f"{number:g} m"
    else:
        text = str(value).strip().lower()
        if text in _UNIT_NAMES:
            return text, _UNIT_NAMES[text]
        try:
            number = float(text)
        except ValueError:
            raise UnitError(
                f"unknown unit {value!r}; use m, ft (international foot), us-ft (US survey foot), km "
                "or the number of metres per unit"
            ) from None
        name = f"{number:g} m"
    if not (number > 0 and number < 1e7):
        raise UnitError(f"units must be a positive number of metres per unit, got {value!r}")
    return name, number


# --------------------------------------------------------------------------- GeoTIFF keys


def _unit_code(code: int, key: str, size: float | None) -> tuple[str, float]:
    if code == _USER_DEFINED:
        if size is not None and 0 < size < 1e7:
            return f"user-defined unit of {size:g} m", size
        raise UnitError(f"{key} is user-defined (32767) without a unit size")
    if code in UNIT_CODES:
        return UNIT_CODES[code]
    if code in _ANGULAR:
        raise UnitError(f"{key} is an angular unit (EPSG {code}): the coordinates are not lengths")
    raise UnitError(f"{key} names EPSG unit {code}, which cloud2grid does not know")


def _metric_epsg(code: int) -> bool:
    """Projected EPSG systems whose unit is the metre: UTM zones and a few common ones."""
    return (
        32601 <= code <= 32660  # WGS 84 / UTM north
        or 32701 <= code <= 32760  # WGS 84 / UTM south
        or 26901 <= code <= 26923  # NAD83 / UTM
        or 6330 <= code <= 6351  # NAD83(2011) / UTM
        or 25828 <= code <= 25838  # ETRS89 / UTM
        or 3040 <= code <= 3051  # ETRS89 / TM
        or 2955 <= code <= 2962  # NAD83(CSRS) / UTM
        or 31466 <= code <= 31469  # DHDN / Gauss-Kruger
        or 28348 <= code <= 28358  # GDA94 / MGA
        or 7846 <= code <= 7859  # GDA2020 / MGA
        or code in (3857, 2056, 21781, 27700, 2154, 3035, 3006, 5514, 28992, 31370, 2193, 3067)
    )


Unit = tuple[str, float]


def _geokey_units(
    keys: dict[int, int], doubles: Sequence[float]
) -> tuple[Unit | None, Unit | None, list[str]]:
    """(horizontal, vertical) units stated by the GeoTIFF keys (None where not stated); notes."""
    notes: list[str] = []
    model = keys.get(1024)
    if model == 2:
        raise UnitError("the GeoTIFF keys give a geographic CRS (longitude/latitude in degrees)")
    if model == 3:
        notes.append("the GeoTIFF keys give a geocentric CRS (ECEF); z is not up")
    size = None
    if 3077 in keys and 0 <= keys[3077] < len(doubles):
        size = float(doubles[keys[3077]])
    horizontal: tuple[str, float] | None = None
    if 3076 in keys:
        horizontal = _unit_code(keys[3076], "ProjLinearUnitsGeoKey", size)
    elif 3072 in keys and keys[3072] != _USER_DEFINED:
        code = keys[3072]
        if _metric_epsg(code):
            horizontal = ("metre", 1.0)
            notes.append(f"unit from the CRS code EPSG:{code} (metres)")
        else:
            raise UnitError(
                f"the CRS is EPSG:{code} and the file does not state its unit (no ProjLinearUnitsGeoKey)"
            )
    vertical = None
    if 4099 in keys:
        vertical = _unit_code(keys[4099], "VerticalUnitsGeoKey", None)
    return horizontal, vertical, notes


# --------------------------------------------------------------------------- WKT


@dataclass
class WktNode:
    keyword: str
    args: list[str | WktNode]

    def children(self, *keywords: str) -> list[WktNode]:
        return [a for a in self.args if isinstance(a, WktNode) and a.keyword in keywords]


_MAX_WKT_DEPTH = 64


def wkt_tree(text: str) -> WktNode:
    """Parse OGC WKT (1 or 2) into nodes, iteratively (no recursion limit), ValueError if malformed."""
    stack: list[WktNode] = []
    root: WktNode | None = None
    i, n = 0, len(text)
    word = ""
    while i < n:
        ch = text[i]
        if ch == '"':
            j = i + 1
            buf = []
            while j < n:
                if text[j] == '"':
                    if j + 1 < n and text[j + 1] == '"':  # "" escapes a quote
                        buf.append('"')
                        j += 2
                        continue
                    break
                buf.append(text[j])
                j += 1
            if j >= n:
                raise ValueError("unterminated string in WKT")
            if not stack:
                raise ValueError("string outside any WKT element")
            stack[-1].args.append("".join(buf))
            i = j + 1
            continue
        if ch in "[(":
            node = WktNode(word.strip().upper(), [])
            if not node.keyword:
                raise ValueError("WKT element without a keyword")
            word = ""
            if stack:
                stack[-1].args.append(node)
            elif root is None:
                root = node
            else:
                raise ValueError("text after the WKT element")
            stack.append(node)
            if len(stack) > _MAX_WKT_DEPTH:
                raise ValueError(f"WKT nested deeper than {_MAX_WKT_DEPTH} levels")
        elif ch in "])":
            if not stack:
                raise ValueError("unbalanced ']' in WKT")
            if word.strip():
                stack[-1].args.append(word.strip())
            word = ""
            stack.pop()
        elif ch == ",":
            if not stack:
                raise ValueError("',' outside any WKT element")
            if word.strip():
                stack[-1].args.append(word.strip())
            word = ""
        else:
            word += ch
        i += 1
    if stack or root is None:
        raise ValueError("unbalanced or empty WKT")
    return root


def _wkt_unit(node: WktNode) -> tuple[str, float] | None:
    """The length unit that applies to ``node`` (its own UNIT/LENGTHUNIT, or the axes' one)."""
    units = node.children("UNIT", "LENGTHUNIT")
    if not units:
        for cs in node.children("CS", "AXIS"):
            units = cs.children("UNIT", "LENGTHUNIT")
            if units:
                break
    if not units:
        for axis in node.children("AXIS"):
            units = axis.children("LENGTHUNIT", "UNIT")
            if units:
                break
    if not units:
        return None
    u = units[-1]
    if len(u.args) < 2 or not isinstance(u.args[0], str) or not isinstance(u.args[1], str):
        raise UnitError("WKT UNIT without a name and a conversion factor")
    try:
        factor = float(u.args[1])
    except ValueError:
        raise UnitError(f"WKT UNIT factor {u.args[1]!r} is not a number") from None
    if not (factor > 0 and factor < 1e7):
        raise UnitError(f"WKT UNIT factor {factor} is not a plausible number of metres")
    return u.args[0], factor


_PROJECTED = ("PROJCS", "PROJCRS", "PROJECTEDCRS")
_GEOGRAPHIC = ("GEOGCS", "GEOGCRS", "GEOGRAPHICCRS", "GEODCRS", "GEODETICCRS")
_VERTICAL = ("VERT_CS", "VERTCS", "VERTCRS", "VERTICALCRS")
_COMPOUND = ("COMPD_CS", "COMPOUNDCRS")


def _wkt_units(text: str) -> tuple[Unit | None, Unit | None, list[str]]:
    try:
        root = wkt_tree(text.strip().rstrip("\x00"))
    except ValueError as exc:
        raise UnitError(f"the WKT coordinate system cannot be parsed ({exc})") from None
    notes: list[str] = []
    parts = root.children(*_PROJECTED, *_GEOGRAPHIC, *_VERTICAL) if root.keyword in _COMPOUND else [root]
    horizontal: tuple[str, float] | None = None
    vertical: tuple[str, float] | None = None
    for part in parts:
        if part.keyword in _PROJECTED:
            horizontal = _wkt_unit(part)
            if horizontal is None:
                raise UnitError("the WKT projected CRS states no length unit")
        elif part.keyword in _GEOGRAPHIC:
            if root.keyword in _GEOGRAPHIC or root.keyword in _COMPOUND:
                raise UnitError("the WKT CRS is geographic (longitude/latitude in degrees)")
        elif part.keyword in _VERTICAL:
            vertical = _wkt_unit(part)
        elif part.keyword == "GEOCCS":
            horizontal = _wkt_unit(part)
            notes.append("the WKT CRS is geocentric (ECEF); z is not up")
    if root.keyword == "GEOCCS":
        horizontal = _wkt_unit(root)
    if root.keyword not in (*_PROJECTED, *_GEOGRAPHIC, *_VERTICAL, *_COMPOUND, "GEOCCS"):
        raise UnitError(f"the WKT coordinate system starts with {root.keyword!r}, not a CRS")
    return horizontal, vertical, notes


# --------------------------------------------------------------------------- both


def crs_units(
    geokeys: dict[int, int] | None, doubles: Sequence[float], wkt: str | None, prefer_wkt: bool
) -> CrsUnits | None:
    """Metres per unit from the file's CRS records (None when the file states no CRS unit).

    The preferred record (WKT when the LAS 1.4 global-encoding WKT bit is set, else the GeoTIFF
    keys) gives the horizontal unit, the other one when it states none; a vertical unit stated
    by either is used, else z is taken in the horizontal unit.

    Raises:
        UnitError: degrees, an unknown or missing unit, or two records that disagree.
    """
    keys_h, keys_v, keys_notes = _geokey_units(geokeys, doubles) if geokeys else (None, None, [])
    wkt_h, wkt_v, wkt_notes = _wkt_units(wkt) if wkt else (None, None, [])
    order = [(wkt_h, wkt_v), (keys_h, keys_v)] if prefer_wkt else [(keys_h, keys_v), (wkt_h, wkt_v)]
    horizontal = order[0][0] or order[1][0]
    if horizontal is None:
        return None
    if keys_h is not None and wkt_h is not None and abs(keys_h[1] / wkt_h[1] - 1.0) > 1e-6:
        raise UnitError(f"the GeoTIFF keys and the WKT disagree on the unit ({keys_h[0]} vs {wkt_h[0]})")
    vertical = order[0][1] or order[1][1]
    notes = [*keys_notes, *wkt_notes]
    if vertical is None:
        notes.append(f"vertical unit not stated: z taken in the horizontal unit ({horizontal[0]})")
        vertical = horizontal
    return CrsUnits(horizontal[1], vertical[1], horizontal[0], vertical[0], tuple(notes))
