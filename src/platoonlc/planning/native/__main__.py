"""``python -m platoonlc.planning.native build`` builds the native QP path; ``check`` says
whether it can be used here."""

from platoonlc.planning.hpipm import main

raise SystemExit(main())
