"""Experiments tried and set aside: code kept runnable beside the benchmarks, not part of rplan."""
