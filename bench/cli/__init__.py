"""The `trajset-bench` command line: `main` (the parser and the entry point), one module per
command group (`data`, `evaluate`, `train`, `inputs`, `tables`, `leaderboard`) and the options
they share (`options`)."""
