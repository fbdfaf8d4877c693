"""Side-by-side speed benchmarks (``python -m benchmarks.<name>``); results go to RESULTS.md."""
