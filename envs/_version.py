"""The installed combrl version, recorded in run folders and in every score's provenance."""

from importlib.metadata import PackageNotFoundError, version

__all__ = ["combrl_version"]


def combrl_version() -> str:
    """The version of the installed ``combrl`` distribution, or ``unknown`` when run from a
    source tree that was never installed."""
    try:
        return version("combrl")
    except PackageNotFoundError:
        return "unknown"
