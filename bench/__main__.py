"""`python -m bench` is the `trajset-bench` CLI."""

from bench.cli.main import main

raise SystemExit(main())
