"""Cube-3 client library, simulated scanner and viewer."""
