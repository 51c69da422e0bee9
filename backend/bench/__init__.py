"""Benchmarks: each module has run(quick) -> a Markdown section for BENCHMARKS.md."""
