"""One exception hierarchy for everything cloud2grid raises on purpose.

Every error carries an ``exit_code`` that the CLI returns, and — for input
errors — the offending path, so the message always names the file and the
problem: ``"scan.pcd: truncated data: header says 1000 points, file holds 812"``.
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "Cloud2GridError",
    "ConfigError",
    "CorruptFileError",
    "EmptyCloudError",
    "FarOutliersError",
    "GridTooLargeError",
    "InputError",
    "InputNotFoundError",
    "MissingFieldsError",
    "NoFloorError",
    "OutputError",
    "UnitsError",
    "UnknownFormatError",
    "UnsupportedDtypeError",
]


class Cloud2GridError(Exception):
    """Base of every error cloud2grid raises deliberately."""

    exit_code: int = 1

    def __init__(self, message: str, path: str | Path | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.problem = message
        super().__init__(f"{self.path}: {message}" if self.path is not None else message)


class ConfigError(Cloud2GridError):
    """Invalid parameters, config file, method name or option combination (exit 2)."""

    exit_code = 2


class InputError(Cloud2GridError):
    """The input data cannot be used (exit 3)."""

    exit_code = 3


class InputNotFoundError(InputError):
    """The input file does not exist or is not a readable file."""


class UnknownFormatError(InputError):
    """No reader is registered for the file type."""


class CorruptFileError(InputError):
    """Truncated or corrupt data, or a header that does not match the data."""


class UnsupportedDtypeError(InputError):
    """The data has a type cloud2grid cannot use as coordinates."""


class MissingFieldsError(InputError):
    """The cloud has no x/y/z (or other required) fields."""


class EmptyCloudError(InputError):
    """The cloud holds no points, or no finite ones."""


class NoFloorError(InputError):
    """Floor alignment was asked for, no plausible floor was found, and nothing else places the ground."""


class UnitsError(InputError):
    """The file's coordinate units cannot be told or converted to metres (degrees, an unknown unit)."""


class GridTooLargeError(InputError):
    """The grid asked for would exceed the cell cap (a stray far point, or too fine a resolution)."""


class FarOutliersError(GridTooLargeError):
    """A handful of far-away points would set the grid's extent (stray returns, a bad point)."""


class OutputError(Cloud2GridError):
    """An output could not be written (exit 4)."""

    exit_code = 4
