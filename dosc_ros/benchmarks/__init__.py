"""Benchmarks behind ``dosc-ros bench`` (they print figures; they are not tests)."""
