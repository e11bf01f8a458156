"""``python -m world``: the world process (see world.world)."""
import sys

from world.world import main

sys.exit(main())
