"""Benchmarks: commands that print one JSON line of numbers (never timed tests)."""
