"""``hail emulate crazyflie``: Crazyflies speaking CRTP over UDP on loopback."""


def main(argv=None) -> int:
    from .cli import main as run

    return run(argv)
