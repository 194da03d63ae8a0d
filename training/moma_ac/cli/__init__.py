"""Console entry points: moma-train, moma-eval, moma-export."""
