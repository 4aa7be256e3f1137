"""Benchmark scripts behind ``make bench``: figures are ratios measured side by side in one run, never asserts."""
