"""The performance suite: ``python -m benchmarks.run`` (or ``make bench`` / ``make bench-quick``)."""
