"""``python -m hail_drivers.crazyflie.emulator``: the same as ``hail emulate crazyflie``."""

import sys

from .cli import main

sys.exit(main())
