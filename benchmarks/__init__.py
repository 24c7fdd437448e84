import pipeline  # noqa: F401  (sets the OpenMP spin count before any benchmark imports torch)
