"""Exception types raised by cprpn; every user-facing failure is one of these."""
from __future__ import annotations


class CprpnError(Exception):
    """Base class of every error cprpn raises on purpose."""


class InvalidPointError(CprpnError, ValueError):
    """A start or goal lies outside the map or inside an (inflated) obstacle.

    ``name`` is "start" or "goal"; ``point`` is the (x, y) pixel point given.
    """

    def __init__(self, name: str, point: tuple[float, float], reason: str) -> None:
        self.name = name
        self.point = (float(point[0]), float(point[1]))
        self.reason = reason
        super().__init__(f"{name} ({self.point[0]:g}, {self.point[1]:g}) is {reason}")


class MapFormatError(CprpnError, ValueError):
    """A map file is missing, malformed or uses an unsupported format."""


class DatasetError(CprpnError):
    """A dataset folder or shard is missing, corrupt or inconsistent."""


class WeightsError(CprpnError):
    """A model checkpoint is missing, corrupt or does not match the model."""


class ConfigError(CprpnError, ValueError):
    """An unknown or invalid configuration key/value was given."""


class ResourceLimitError(CprpnError):
    """A job would need more memory than the configured limit, so it is refused before it
    allocates (rather than ending in an allocation traceback or an OOM kill)."""
