"""Benchmarks (installed as cube3_bench): each prints a table and writes JSON. Not part of the tests."""
