"""``python -m mocap2anim`` runs the command line."""

from .cli import main

raise SystemExit(main())
