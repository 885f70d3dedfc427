"""Stored result CSVs, shipped with the package: `paper/` (transcribed from the paper) and
`embedded/` (golden copies computed on the embedded dataset)."""
