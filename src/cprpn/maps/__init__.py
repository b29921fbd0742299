"""Maps: the shared occupancy-grid type, map file formats and the random forest generator.

Names are re-exported lazily (PEP 562): ``import cprpn.maps.grid`` for a constant must not load
the image and YAML libraries the formats need, nor OpenCV (``cprpn --help`` stays light).
"""
from __future__ import annotations

from cprpn._lazy import lazy_exports

_EXPORTS = {
    "DENSITIES": "cprpn.maps.forest", "FOREST_VERSION": "cprpn.maps.forest",
    "random_forest": "cprpn.maps.forest",
    "OccupancyGrid": "cprpn.maps.grid", "inflate_mask": "cprpn.maps.grid",
    "ScenarioRow": "cprpn.maps.io", "load_map": "cprpn.maps.io", "load_scen": "cprpn.maps.io",
    "save_map": "cprpn.maps.io",
}
__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
