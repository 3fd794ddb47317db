"""Benchmarks of swarmsim (``swarmsim bench``): one module per suite, each with
``run_benchmarks(quick) -> list[dict]``."""
