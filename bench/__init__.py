"""Benchmarks of dr_qp: ``dr-qp bench`` (see :mod:`bench.run`).

* :mod:`bench.scenes`: the deterministic tick every measurement gets;
* :mod:`bench.naive`: the straightforward NumPy implementation of pinv mode, for comparison;
* :mod:`bench.memory`: peak memory of a process that runs only the controller;
* :mod:`bench.run`: the command, its tables, its JSON and the targets.
"""
