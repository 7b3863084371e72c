"""Trivial pass-through FMUs with our FMUs' interface: the FMI floor of the closed loop (bench_loop)."""
