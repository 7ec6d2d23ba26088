"""Benchmarks (run with ``tavi bench``); results are recorded in BENCHMARKS.md, never asserted in tests."""
