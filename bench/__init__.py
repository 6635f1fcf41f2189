"""clshade's benchmarks: what accuracy costs in time, throughput against the
machine's limit and against peers, a whole frame against VTK, scaling and
per-stage costs.  Run `python -m bench --help`; results in bench/results/,
the report in bench/REPORT.md."""
