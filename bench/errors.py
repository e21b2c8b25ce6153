"""Errors the CLI reports as one line (exit code 2)."""


class BenchError(RuntimeError):
    """A harness-level failure with a message meant for the user (names file/frame and the problem)."""


def expected_errors() -> tuple[type[BaseException], ...]:
    """The exception classes that are expected failures (bad input, missing files, a full disk...):
    the CLI reports them as one line (exit 2), sweeps and regression cases as the cell's error."""
    from bench.io import OutputError
    from bench.loaders.base import DataError
    from ngel.config import ConfigError
    from ngel.mapping.manager import MapMemoryError
    from ngel.textfile import TextFileError
    from ngel.tracking.orbslam3 import OrbSlam3Error
    from ngel.tracking.vocab import VocabError
    from ngel.tracking.worker import TrackerCrashed

    return (DataError, ConfigError, OutputError, FileNotFoundError, MapMemoryError, OrbSlam3Error, VocabError,
            TrackerCrashed, TextFileError, BenchError)
