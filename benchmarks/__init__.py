"""Speed measurements. Each module prints a table and writes JSON to benchmarks/results/."""
