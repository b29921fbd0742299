"""Maps: the shared occupancy-grid type, map file formats and the random forest generator."""
from cprpn.maps.forest import DENSITIES, FOREST_VERSION, random_forest
from cprpn.maps.grid import OccupancyGrid, inflate_mask
from cprpn.maps.io import ScenarioRow, load_map, load_scen, save_map

__all__ = [
    "DENSITIES", "FOREST_VERSION", "OccupancyGrid", "ScenarioRow", "inflate_mask", "load_map",
    "load_scen", "random_forest", "save_map",
]
