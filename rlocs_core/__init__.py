"""rlocs core: the stages of retrieval-based re-localization and the contracts between them."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rlocs")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"
