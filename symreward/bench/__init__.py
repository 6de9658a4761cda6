"""The benchmarks, in one room above the trainers and the backends they measure.

* :mod:`symreward.bench.training`: training throughput on one core and on the whole machine
  against this machine's arithmetic ceilings (``symreward bench``), with what it trains
  (:mod:`symreward.bench.workload`), the whole-machine pool (:mod:`symreward.bench.parallel`)
  and the FLOPs per env step (:mod:`symreward.bench.flops`);
* :mod:`symreward.bench.backends`: one generation on each backend side by side
  (``symreward bench-backends``);
* :mod:`symreward.bench.report`: what the two commands print.

Importing this package imports nothing (``training`` imports torch).
"""
