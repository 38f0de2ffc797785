"""``python -m dr_qp_cli``: the same as ``dr-qp``."""

from .main import main

raise SystemExit(main())
