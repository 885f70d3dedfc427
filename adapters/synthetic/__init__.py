"""The embedded dataset: a generated town written in the real on-disk formats."""
