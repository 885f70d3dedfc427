"""`python -m bench` is the `trajset-bench` CLI."""

from bench.cli import main

raise SystemExit(main())
