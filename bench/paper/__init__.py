"""The paper's outputs: table and figure specs, the tables, the figures, their drawings, the
per-sample errors stored beside them, and the nightly run on real subsets."""
