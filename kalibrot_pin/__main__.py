"""``python -m kalibrot_pin`` runs the command-line tool."""

from kalibrot_pin.cli import main

raise SystemExit(main())
