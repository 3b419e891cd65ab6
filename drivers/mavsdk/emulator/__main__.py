"""``python -m hail_drivers.mavsdk.emulator``: the same as ``hail emulate px4``."""

import sys

from .cli import main

sys.exit(main())
