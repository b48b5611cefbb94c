"""dex: dexterous manipulation of articulated objects from a prior dexterous grasp pose."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("dex")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+local"
