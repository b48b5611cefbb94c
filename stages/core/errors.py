"""The ``DexError`` family.

The CLI catches ``DexError`` only, prints its one-line message to stderr and exits with the
class's ``exit_code``; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class DexError(Exception):
    """Base of every error the user can fix. The message says what is wrong and what to do."""

    exit_code = 1

    def __init__(self, message: str) -> None:
        if not message:
            raise ValueError("a DexError needs a message")
        super().__init__(message)


class InputNotFoundError(DexError):
    """An input path does not exist."""

    exit_code = 3


class NotAnArtifactError(DexError):
    """A path exists but is not a Zarr group written by dex."""

    exit_code = 4


class SchemaMismatchError(DexError):
    """An artifact has another schema than the one expected."""

    exit_code = 5


class SchemaVersionError(DexError):
    """An artifact was written with an older or newer schema version."""

    exit_code = 6


class CorruptArtifactError(DexError):
    """An artifact is incomplete or damaged (missing arrays or chunk files)."""

    exit_code = 7


class ConfigError(DexError):
    """An option or config value is invalid."""

    exit_code = 8


class UnknownNameError(ConfigError):
    """A name (task, stage, proposer, profile...) is not one of the known ones."""

    exit_code = 9


class PipelineError(DexError):
    """pipeline.toml cannot be parsed or is inconsistent (syntax, unknown field, cycle)."""

    exit_code = 10


class StageFailedError(DexError):
    """A stage run by ``dex run`` exited non-zero."""

    exit_code = 11


class OutputExistsError(DexError):
    """An output exists and ``--overwrite`` was not given."""

    exit_code = 12


class SimulationError(DexError):
    """The simulation cannot be built or stepped (asset missing, bad URDF)."""

    exit_code = 13


class NotSegmentedError(DexError):
    """A scene artifact has no functional-part mask yet (`dex segment` adds it)."""

    exit_code = 14


def check_range(name: str, value: float, low: float | None = None, high: float | None = None,
                low_open: bool = False, high_open: bool = False) -> float:
    """Return ``value`` as a float if it is finite and within the bounds, else raise ConfigError.

    NaN passes every comparison (``nan < 0`` is False), so finiteness is checked first.
    """
    import math

    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    if low is not None and (x <= low if low_open else x < low):
        raise ConfigError(f"{name} must be {'>' if low_open else '>='} {low}, got {value!r}")
    if high is not None and (x >= high if high_open else x > high):
        raise ConfigError(f"{name} must be {'<' if high_open else '<='} {high}, got {value!r}")
    return x


def check_finite_fields(config: object) -> None:
    """Raise ConfigError if any float field of the dataclass ``config`` (or any float in a
    list/tuple field) is NaN or infinite, naming it as the command-line option it comes from.

    Every stage config calls this first in ``__post_init__``; the range of each value is then
    checked where the stage defines its meaning (NaN passes ``x < 0``, so this comes first).
    """
    import dataclasses

    for f in dataclasses.fields(config):  # type: ignore[arg-type]
        check_finite_option(f.name, getattr(config, f.name))


def check_finite_option(name: str, value: object) -> None:
    """Raise ConfigError if ``value`` (or any item of a list/tuple ``value``) is a non-finite
    float, naming it as the option ``--name``."""
    import math

    for v in value if isinstance(value, (list, tuple)) else [value]:
        if isinstance(v, float) and not math.isfinite(v):
            raise ConfigError(f"--{name.replace('_', '-')} must be a finite number, got {v}; "
                              "pass a finite value")
