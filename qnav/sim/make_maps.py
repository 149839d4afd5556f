"""`python -m qnav.sim.make_maps [FOLDER]`: write the maps qnav ships (qnav/maps by default), generated, not
downloaded."""

import sys
from pathlib import Path

from qnav.sim.maps import SHIPPED, write_shipped

if __name__ == "__main__":
    for written in write_shipped(Path(sys.argv[1]) if len(sys.argv) > 1 else SHIPPED):
        print(f"wrote {written}")
