"""Studies over many runs, the code behind the benchmark scripts and their tests: the error against run time
(accuracy.py, benchmarks/study.py) and the stability suite (stability.py, benchmarks/stability.py)."""
