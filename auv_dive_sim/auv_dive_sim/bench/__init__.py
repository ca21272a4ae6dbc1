"""`auv-dive bench`: what a step costs, measured on this machine."""
from .cases import bench_table_markdown, run_bench

__all__ = ["run_bench", "bench_table_markdown"]
