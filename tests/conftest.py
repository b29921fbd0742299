"""Shared test settings: where the real maps from other projects live (read-only)."""
from cprpn.bench.suites import default_maps_dir

# $CPRPN_MAPS_DIR, ../shared/maps beside the repository, or /work/shared/maps (see default_maps_dir)
SHARED_MAPS = default_maps_dir()
