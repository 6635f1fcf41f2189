"""clshade's benchmarks: what accuracy costs in time, throughput against the
machine's limit and against peers, a whole frame against VTK, scaling and
per-stage costs.  Run `python -m bench --help`; results in bench/results/,
the report in bench/REPORT.md."""
import os

# numpy asks the kernel for transparent huge pages for large arrays.  Where
# huge pages are granted on fault with compaction (THP "madvise" defrag, and
# in virtual machines), fresh memory then costs several times more: a 4K
# frame, whose G-buffer is new memory, rasterized in 4.8 s instead of 2.2 s
# on the reference machine.  The benchmarks run with numpy's switch off
# (unless it is set already); the environment record says which.
os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")
