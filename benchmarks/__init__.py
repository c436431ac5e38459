"""Benchmarks: throughput and learning quality, measured, never asserted in the timed test suite."""
