"""``python -m mocap2anim`` runs the command line."""

from .cli import main

if __name__ == "__main__":      # not when a spawned batch worker imports this module
    raise SystemExit(main())
