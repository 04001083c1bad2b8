"""One aircraft's own computation, without I/O: models, feedback linearization, limits."""
