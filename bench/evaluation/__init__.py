"""Evaluation: the method loop (`harness`), the submissions (`nuscenes_json`, `av2_parquet`,
one dispatcher `submissions` above both) and the public check suite (`checks`)."""
